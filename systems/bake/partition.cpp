// Bake stage: vertex partition into domains (paper §4.1, DESIGN §2 "Partition" and "Domain
// state"): raw labels per method, dense renumbering, tet classification, interfaces, per-domain
// mass / rest centre / rest inertia / pieces, validation, and a coloured PLY for inspection.
#include "systems/bake/partition.hpp"

#include "quilt/engine/fem/boundary_faces.hpp"

#include <metis.h>

#include <algorithm>
#include <cstdio>
#include <array>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <functional>
#include <map>
#include <numeric>
#include <sstream>
#include <string>
#include <unordered_map>
#include <utility>

#include "quilt/engine/io/atomic_file.hpp"

namespace quilt {
namespace {

constexpr const char* kKey = "domains";  // under the body's key (BodyBuild::blame adds it)

const char* method_name(PartitionMethod m) {
  switch (m) {
    case PartitionMethod::Single: return "single";
    case PartitionMethod::Metis: return "metis";
    case PartitionMethod::Planes: return "planes";
    case PartitionMethod::Boxes: return "boxes";
    case PartitionMethod::Labels: return "labels";
  }
  return "?";
}

Error settings_error(const std::string& message) { return Error{"", 0, kKey, message}; }

/// Union-find with path halving; union by smaller root id so results are deterministic.
struct DisjointSets {
  std::vector<int> parent;
  explicit DisjointSets(int n) : parent(static_cast<size_t>(n)) {
    std::iota(parent.begin(), parent.end(), 0);
  }
  int find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void unite(int a, int b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[a] = b;
  }
};

/// Renumbers arbitrary raw labels densely, in ascending order of the smallest vertex id that
/// carries each label (vertex order = order of first appearance). Labels with no vertex vanish.
template <class Raw>
std::vector<int> renumber_dense(const std::vector<Raw>& raw) {
  std::unordered_map<Raw, int> id;
  std::vector<int> out(raw.size());
  for (size_t v = 0; v < raw.size(); ++v) {
    auto [it, inserted] = id.try_emplace(raw[v], static_cast<int>(id.size()));
    out[v] = it->second;
  }
  return out;
}

/// Vertex adjacency graph in CSR form (vertices adjacent when they share a tet; no self loops).
void build_vertex_graph(const TetMesh& mesh, std::vector<idx_t>& xadj, std::vector<idx_t>& adjncy) {
  const int n = mesh.vertex_count();
  // vertex -> incident tets (CSR)
  std::vector<int> start(static_cast<size_t>(n) + 1, 0);
  for (const auto& t : mesh.tets)
    for (int v : t) ++start[v + 1];
  for (int v = 0; v < n; ++v) start[v + 1] += start[v];
  std::vector<int> inc(static_cast<size_t>(start[n]));
  {
    std::vector<int> fill(start.begin(), start.end() - 1);
    for (int e = 0; e < mesh.tet_count(); ++e)
      for (int v : mesh.tets[e]) inc[fill[v]++] = e;
  }
  xadj.assign(static_cast<size_t>(n) + 1, 0);
  adjncy.clear();
  adjncy.reserve(static_cast<size_t>(start[n]) * 2);
  std::vector<int> nb;
  for (int v = 0; v < n; ++v) {
    nb.clear();
    for (int k = start[v]; k < start[v + 1]; ++k)
      for (int w : mesh.tets[inc[k]])
        if (w != v) nb.push_back(w);
    std::sort(nb.begin(), nb.end());
    nb.erase(std::unique(nb.begin(), nb.end()), nb.end());
    for (int w : nb) adjncy.push_back(static_cast<idx_t>(w));
    xadj[v + 1] = static_cast<idx_t>(adjncy.size());
  }
}

bool graph_connected(int n, const std::vector<idx_t>& xadj, const std::vector<idx_t>& adjncy) {
  if (n == 0) return true;
  std::vector<char> seen(static_cast<size_t>(n), 0);
  std::vector<int> stack{0};
  seen[0] = 1;
  int count = 1;
  while (!stack.empty()) {
    const int v = stack.back();
    stack.pop_back();
    for (idx_t k = xadj[v]; k < xadj[v + 1]; ++k) {
      const int w = static_cast<int>(adjncy[k]);
      if (!seen[w]) {
        seen[w] = 1;
        ++count;
        stack.push_back(w);
      }
    }
  }
  return count == n;
}

const char* metis_status_name(int rc) {
  switch (rc) {
    case METIS_ERROR_INPUT: return "METIS_ERROR_INPUT (bad input)";
    case METIS_ERROR_MEMORY: return "METIS_ERROR_MEMORY (out of memory)";
    case METIS_ERROR: return "METIS_ERROR";
    default: return "unknown METIS status";
  }
}

Result<std::vector<int>> metis_labels(const TetMesh& mesh, const PartitionSettings& s,
                                      Warnings& warnings) {
  const int n = mesh.vertex_count();
  std::vector<idx_t> xadj, adjncy;
  build_vertex_graph(mesh, xadj, adjncy);
  // METIS refuses CONTIG on a disconnected graph (and prints while doing so); ask for it only
  // when the graph is connected, and rely on the pieces warning otherwise.
  const bool connected = graph_connected(n, xadj, adjncy);

  idx_t nvtxs = n, ncon = 1, nparts = s.count, objval = 0;
  std::vector<idx_t> part(static_cast<size_t>(n), 0);
  idx_t options[METIS_NOPTIONS];
  auto run = [&](bool contig) {
    METIS_SetDefaultOptions(options);
    options[METIS_OPTION_SEED] = s.seed;
    options[METIS_OPTION_CONTIG] = contig ? 1 : 0;
    options[METIS_OPTION_NUMBERING] = 0;
    return METIS_PartGraphKway(&nvtxs, &ncon, xadj.data(), adjncy.data(), nullptr, nullptr,
                               nullptr, &nparts, nullptr, nullptr, options, &objval,
                               part.data());
  };
  int rc = run(connected);
  if (rc != METIS_OK && connected) {
    warnings.push_back(std::string("metis: contiguous partitioning failed (") +
                       metis_status_name(rc) + "); retried without METIS_OPTION_CONTIG");
    rc = run(false);
  }
  if (rc != METIS_OK)
    return settings_error(std::string("metis: METIS_PartGraphKway into ") +
                          std::to_string(s.count) + " parts failed: " + metis_status_name(rc));
  std::vector<int> raw(part.begin(), part.end());
  return raw;
}

// METIS keeps parts connected through graph edges, not through own tets, so it leaves
// vertices every one of whose tets is a coupling tet (measured: 1 such vertex in 4 of 11
// armadillo_101k domains). Such a vertex has no own element: nothing in its domain resists its
// deformation. Move each to the domain owning most of its tets' other vertices, a few passes.
void adopt_stranded_vertices(const TetMesh& mesh, std::vector<int>& label) {
  const int n = mesh.vertex_count();
  std::vector<std::vector<int>> tets_of(n);
  for (int t = 0; t < mesh.tet_count(); ++t)
    for (int v : mesh.tets[t]) tets_of[v].push_back(t);
  for (int pass = 0; pass < 8; ++pass) {
    bool changed = false;
    for (int v = 0; v < n; ++v) {
      bool has_own = false;
      for (int t : tets_of[v]) {
        bool own = true;
        for (int u : mesh.tets[t]) own = own && label[u] == label[v];
        has_own = has_own || own;
      }
      if (has_own || tets_of[v].empty()) continue;
      // Prefer a domain in which some incident tet would become an own element (its other
      // three vertices all there); otherwise the domain owning most neighbouring vertices.
      std::map<int, int> completes, votes;
      for (int t : tets_of[v]) {
        int first = -1;
        bool same = true;
        for (int u : mesh.tets[t]) {
          if (u == v) continue;
          ++votes[label[u]];
          if (first < 0) first = label[u];
          same = same && label[u] == first;
        }
        if (same) ++completes[first];
      }
      const auto& pick = completes.empty() ? votes : completes;
      int best = label[v], best_votes = -1;
      for (const auto& [dom, c] : pick)
        if (c > best_votes) best = dom, best_votes = c;
      if (best != label[v]) {
        label[v] = best;
        changed = true;
      }
    }
    if (!changed) break;
  }
}

Result<std::vector<int>> plane_labels(const TetMesh& mesh, const PartitionSettings& s) {
  if (s.planes.size() > 63)
    return settings_error("planes: " + std::to_string(s.planes.size()) +
                          " planes given; at most 63 are supported");
  for (size_t p = 0; p < s.planes.size(); ++p) {
    const auto& pl = s.planes[p];
    if (!pl.allFinite() || pl.head<3>().squaredNorm() == 0.0)
      return settings_error("planes: plane " + std::to_string(p) +
                            " needs a finite, non-zero normal");
  }
  const int n = mesh.vertex_count();
  std::vector<std::uint64_t> raw(static_cast<size_t>(n), 0);
  for (int v = 0; v < n; ++v) {
    const Vec3 x = mesh.rest_positions.col(v);
    std::uint64_t bits = 0;
    for (size_t p = 0; p < s.planes.size(); ++p) {
      const auto& pl = s.planes[p];
      if (pl.head<3>().dot(x) > pl[3]) bits |= std::uint64_t{1} << p;
    }
    raw[v] = bits;
  }
  // A plane with every vertex on one side splits nothing: the scene would silently run with
  // fewer domains than it names.
  for (size_t p = 0; p < s.planes.size(); ++p) {
    const std::uint64_t bit = std::uint64_t{1} << p;
    const bool any_above = std::any_of(raw.begin(), raw.end(), [&](std::uint64_t b) { return (b & bit) != 0; });
    const bool any_below = std::any_of(raw.begin(), raw.end(), [&](std::uint64_t b) { return (b & bit) == 0; });
    if (!any_above || !any_below) {
      const auto& pl = s.planes[p];
      double lo = 1e300, hi = -1e300;
      for (int v = 0; v < n; ++v) {
        const double d = pl.head<3>().dot(mesh.rest_positions.col(v));
        lo = std::min(lo, d);
        hi = std::max(hi, d);
      }
      char buf[200];
      std::snprintf(buf, sizeof buf,
                    "planes: plane %zu (n·x = %g) does not cut the body: n·x over its vertices lies in [%g, %g]",
                    p, pl[3], lo, hi);
      return Error{"", 0, std::string(kKey) + ".planes", buf};
    }
  }
  return renumber_dense(raw);
}

Result<std::vector<int>> box_labels(const TetMesh& mesh, const PartitionSettings& s) {
  for (size_t b = 0; b < s.boxes.size(); ++b) {
    const auto& [lo, hi] = s.boxes[b];
    if (!lo.allFinite() || !hi.allFinite() || (lo.array() > hi.array()).any())
      return settings_error("boxes: box " + std::to_string(b) +
                            " needs finite corners with min <= max");
  }
  const int n = mesh.vertex_count();
  std::vector<int> raw(static_cast<size_t>(n));
  for (int v = 0; v < n; ++v) {
    const Vec3 x = mesh.rest_positions.col(v);
    int id = static_cast<int>(s.boxes.size());  // the remainder
    for (size_t b = 0; b < s.boxes.size(); ++b) {
      const auto& [lo, hi] = s.boxes[b];
      if ((x.array() >= lo.array()).all() && (x.array() <= hi.array()).all()) {
        id = static_cast<int>(b);
        break;
      }
    }
    raw[v] = id;
  }
  return renumber_dense(raw);
}

Result<std::vector<int>> file_labels(const TetMesh& mesh, const PartitionSettings& s) {
  const std::string& path = s.labels_path;
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{path, 0, kKey, "cannot open the labels file"};
  // One label per vertex of the file, which may hold vertices the loader dropped.
  const bool renumbered = !mesh.source_vertex.empty();
  const size_t n = static_cast<size_t>(renumbered ? mesh.source_vertex_count : mesh.vertex_count());
  std::vector<long long> raw;
  raw.reserve(n);
  std::string line;
  int lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
      if (i >= line.size()) break;
      size_t j = i;
      while (j < line.size() && !std::isspace(static_cast<unsigned char>(line[j]))) ++j;
      const char* b = line.data() + i;
      const char* e = line.data() + j;
      if (*b == '+') ++b;  // from_chars rejects a leading '+'
      long long value = 0;
      auto [ptr, ec] = std::from_chars(b, e, value);
      if (ec != std::errc() || ptr != e || b == e)
        return Error{path, lineno, kKey,
                     "'" + line.substr(i, j - i) + "' is not an integer label"};
      if (raw.size() == n)
        return Error{path, lineno, kKey,
                     "more labels than the mesh's " + std::to_string(n) + " vertices"};
      raw.push_back(value);
      i = j;
    }
  }
  if (raw.size() != n)
    return Error{path, std::max(lineno, 1), kKey,
                 "file ends after " + std::to_string(raw.size()) + " labels; the mesh has " +
                     std::to_string(n) + " vertices (one label per vertex)"};
  if (renumbered) {
    std::vector<long long> kept(mesh.source_vertex.size());
    for (size_t i = 0; i < kept.size(); ++i) kept[i] = raw[static_cast<size_t>(mesh.source_vertex[i])];
    raw = std::move(kept);
  }
  return renumber_dense(raw);
}

// Paper §7: the vertices in the full-space boxes, and with full_space_interfaces those of the
// method's coupling tets grown by `rings` rings of tets, leave the method's domains and form
// full-space domains, one per region connected through shared tets. The method's domains keep
// their order (renumbered densely: one the carve empties vanishes); the regions follow, in the
// order of their smallest vertex. `flag` marks the full-space vertices.
Status carve_full_space(const TetMesh& mesh, const PartitionSettings& s, std::vector<int>& label,
                        std::vector<char>& flag) {
  const int n = mesh.vertex_count();
  for (size_t b = 0; b < s.full_space_boxes.size(); ++b) {
    const auto& [lo, hi] = s.full_space_boxes[b];
    if (!lo.allFinite() || !hi.allFinite() || (lo.array() > hi.array()).any())
      return Error{"", 0, "full_space", "box " + std::to_string(b) + " needs finite corners with min <= max"};
  }
  if (s.full_space_rings < 0 || s.full_space_rings > 64)
    return settings_error("full_space_rings " + std::to_string(s.full_space_rings) + " must lie in [0, 64]");
  flag.assign(static_cast<size_t>(n), 0);
  for (int v = 0; v < n; ++v) {
    const Vec3 x = mesh.rest_positions.col(v);
    for (const auto& [lo, hi] : s.full_space_boxes)
      if ((x.array() >= lo.array()).all() && (x.array() <= hi.array()).all()) flag[v] = 1;
  }
  if (s.full_space_interfaces) {
    for (const auto& t : mesh.tets)
      if (label[t[0]] != label[t[1]] || label[t[0]] != label[t[2]] || label[t[0]] != label[t[3]])
        for (int v : t) flag[v] = 1;
    for (int ring = 0; ring < s.full_space_rings; ++ring) {
      std::vector<char> grown = flag;
      for (const auto& t : mesh.tets)
        if (flag[t[0]] || flag[t[1]] || flag[t[2]] || flag[t[3]])
          for (int v : t) grown[v] = 1;
      flag.swap(grown);
    }
  }
  // A vertex the carve leaves in no own element of its domain (each of its tets holds a
  // full-space vertex or another domain's) would be a stray piece of that domain, moved only by
  // its basis: it joins the full-space vertices (the octopus's arm box left 8 such).
  for (int pass = 0; pass < 8; ++pass) {
    std::vector<char> has_own(static_cast<std::size_t>(n), 0), touches(static_cast<std::size_t>(n), 0);
    for (const auto& t : mesh.tets) {
      const bool any = flag[t[0]] || flag[t[1]] || flag[t[2]] || flag[t[3]];
      const bool own = !any && label[t[0]] == label[t[1]] && label[t[0]] == label[t[2]] && label[t[0]] == label[t[3]];
      for (int v : t) {
        has_own[v] = has_own[v] || own;
        touches[v] = touches[v] || any;
      }
    }
    bool changed = false;
    for (int v = 0; v < n; ++v)
      if (!flag[v] && !has_own[v] && touches[v]) flag[v] = 1, changed = true;
    if (!changed) break;
  }
  const int flagged = static_cast<int>(std::count(flag.begin(), flag.end(), 1));
  if (flagged == 0)
    return Error{"", 0, s.full_space_boxes.empty() ? kKey : "full_space",
                 s.full_space_boxes.empty() ? "full_space_interfaces: the partition has no coupling tets (one domain)"
                                            : "no vertex lies inside the full-space boxes"};
  DisjointSets sets(n);
  for (const auto& t : mesh.tets)
    for (int a = 0; a < 4; ++a)
      for (int b = a + 1; b < 4; ++b)
        if (flag[t[a]] && flag[t[b]]) sets.unite(t[a], t[b]);
  std::vector<int> rest_raw;  // the method's labels of the vertices that stay, in vertex order
  for (int v = 0; v < n; ++v)
    if (!flag[v]) rest_raw.push_back(label[v]);
  const std::vector<int> rest = renumber_dense(rest_raw);
  const int kept = rest.empty() ? 0 : *std::max_element(rest.begin(), rest.end()) + 1;
  std::unordered_map<int, int> region;  // root → domain id
  for (int v = 0, i = 0; v < n; ++v) {
    if (!flag[v]) {
      label[v] = rest[i++];
      continue;
    }
    auto [it, fresh] = region.try_emplace(sets.find(v), kept + static_cast<int>(region.size()));
    label[v] = it->second;
  }
  return Ok{};
}

}  // namespace

Result<PartitionData> compute_partition(const TetMesh& mesh, const VecX& vertex_mass,
                                        const std::vector<char>& pinned,
                                        const PartitionSettings& settings, Warnings& warnings) {
  const int n = mesh.vertex_count();
  const char* mname = method_name(settings.method);
  if (vertex_mass.size() != n)
    return settings_error("vertex_mass has " + std::to_string(vertex_mass.size()) +
                          " entries; the mesh has " + std::to_string(n) + " vertices");
  if (!pinned.empty() && static_cast<int>(pinned.size()) != n)
    return settings_error("pinned has " + std::to_string(pinned.size()) +
                          " flags; the mesh has " + std::to_string(n) + " vertices");

  // ---- 1. a domain id per vertex -------------------------------------------------------------
  PartitionMethod method = settings.method;
  if (method == PartitionMethod::Metis) {
    if (settings.count < 1)
      return settings_error("metis: count " + std::to_string(settings.count) +
                            " must be at least 1");
    if (settings.count > n / 4)
      return settings_error("metis: count " + std::to_string(settings.count) +
                            " is more than n/4 = " + std::to_string(n / 4) + " for " +
                            std::to_string(n) + " vertices (a domain needs at least 4)");
    if (settings.count == 1) method = PartitionMethod::Single;
  }
  Result<std::vector<int>> labels = std::vector<int>();
  switch (method) {
    case PartitionMethod::Single: labels = std::vector<int>(static_cast<size_t>(n), 0); break;
    case PartitionMethod::Metis: {
      labels = metis_labels(mesh, settings, warnings);
      if (labels.ok()) {
        adopt_stranded_vertices(mesh, labels.value());
        labels = renumber_dense(labels.value());
      }
      break;
    }
    case PartitionMethod::Planes: labels = plane_labels(mesh, settings); break;
    case PartitionMethod::Boxes: labels = box_labels(mesh, settings); break;
    case PartitionMethod::Labels:
      if (settings.labels_path.empty() && static_cast<int>(settings.label_values.size()) == n)
        labels = renumber_dense(settings.label_values);
      else if (settings.labels_path.empty() && !mesh.source_vertex.empty() &&
               static_cast<int>(settings.label_values.size()) == mesh.source_vertex_count) {
        std::vector<int> kept(static_cast<size_t>(n));  // labels of the caller's own numbering
        for (int i = 0; i < n; ++i) kept[i] = settings.label_values[mesh.source_vertex[i]];
        labels = renumber_dense(kept);
      } else
        labels = file_labels(mesh, settings);
      break;
  }
  if (!labels.ok()) return labels.error();

  PartitionData out;
  out.domain_of_vertex = std::move(labels).value();
  const int method_domains = n == 0 ? 0 : *std::max_element(out.domain_of_vertex.begin(),
                                                            out.domain_of_vertex.end()) + 1;
  if (method == PartitionMethod::Metis && method_domains != settings.count)
    warnings.push_back("metis: asked for " + std::to_string(settings.count) + " domains, got " +
                       std::to_string(method_domains) + " non-empty ones");
  std::vector<char> full_space;
  if (settings.has_full_space()) {
    auto carved = carve_full_space(mesh, settings, out.domain_of_vertex, full_space);
    if (!carved.ok()) return carved.error();
  }
  const int d = n == 0 ? 0 : *std::max_element(out.domain_of_vertex.begin(),
                                               out.domain_of_vertex.end()) + 1;

  // ---- 2. vertices and local indices ---------------------------------------------------------
  out.domains.resize(static_cast<size_t>(d));
  out.local_index.assign(static_cast<size_t>(n), 0);
  for (int v = 0; v < n; ++v) {
    auto& verts = out.domains[out.domain_of_vertex[v]].vertices;
    out.local_index[v] = static_cast<int>(verts.size());
    verts.push_back(v);
  }

  // ---- 3. classify tets ----------------------------------------------------------------------
  std::map<std::pair<int, int>, std::vector<int>> iface;
  for (int e = 0; e < mesh.tet_count(); ++e) {
    std::array<int, 4> dom;
    for (int a = 0; a < 4; ++a) dom[a] = out.domain_of_vertex[mesh.tets[e][a]];
    std::sort(dom.begin(), dom.end());
    const auto end = std::unique(dom.begin(), dom.end());
    const int k = static_cast<int>(end - dom.begin());
    if (k == 1) {
      out.domains[dom[0]].elements.push_back(e);
      continue;
    }
    out.coupling_elements.push_back(e);
    for (int i = 0; i < k; ++i)
      for (int j = i + 1; j < k; ++j) iface[{dom[i], dom[j]}].push_back(e);
  }
  out.interfaces.reserve(iface.size());
  for (auto& [ab, elems] : iface) {
    InterfaceInfo f;
    f.a = ab.first;
    f.b = ab.second;
    f.elements = std::move(elems);
    out.interfaces.push_back(std::move(f));
  }

  // ---- 4. per-domain rest data, pieces, validation ------------------------------------------
  const auto& X = mesh.rest_positions;
  DisjointSets sets(n);
  for (auto& dom : out.domains)
    for (int e : dom.elements) {
      const auto& t = mesh.tets[e];
      sets.unite(t[0], t[1]);
      sets.unite(t[0], t[2]);
      sets.unite(t[0], t[3]);
    }
  for (int i = 0; i < d; ++i) {
    DomainInfo& dom = out.domains[i];
    const int nv = static_cast<int>(dom.vertices.size());
    if (!full_space.empty() && nv > 0 && full_space[dom.vertices.front()]) dom.full_space = dom.anchored = true;
    if (nv < 4 || dom.elements.empty())
      return Error{"", 0, dom.full_space ? "full_space" : kKey,
                   "domain " + std::to_string(i) + " (" + (dom.full_space ? "full-space" : mname) + "): " + std::to_string(nv) +
                       (nv == 1 ? " vertex and " : " vertices and ") +
                       std::to_string(dom.elements.size()) +
                       " own elements; a domain needs at least 4 vertices and one own element"};
    double m = 0.0;
    Vec3 mx = Vec3::Zero();
    for (int v : dom.vertices) {
      m += vertex_mass[v];
      mx += vertex_mass[v] * X.col(v);
      if (!pinned.empty() && pinned[v]) dom.anchored = true;
    }
    if (!(m > 0.0) || !std::isfinite(m))
      return Error{"", 0, kKey,
                   "domain " + std::to_string(i) + " (" + mname + "): total mass " +
                       std::to_string(m) + " kg; a domain needs a positive mass"};
    dom.mass = m;
    dom.rest_com = mx / m;
    Mat3 J = Mat3::Zero();
    for (int v : dom.vertices) {
      const Vec3 r = X.col(v) - dom.rest_com;
      J += vertex_mass[v] * (r.squaredNorm() * Mat3::Identity() - r * r.transpose());
    }
    dom.rest_inertia = 0.5 * (J + J.transpose());  // exactly symmetric

    std::map<int, int> piece_size;  // root -> count
    for (int v : dom.vertices) ++piece_size[sets.find(v)];
    dom.pieces = static_cast<int>(piece_size.size());
    if (dom.pieces > 1) {
      std::vector<int> sizes;
      for (const auto& [root, c] : piece_size) sizes.push_back(c);
      std::sort(sizes.begin(), sizes.end(), std::greater<int>());
      std::string msg = "domain " + std::to_string(i) + " is in " + std::to_string(dom.pieces) +
                        " disconnected pieces (sizes ";
      const size_t shown = std::min<size_t>(sizes.size(), 8);
      for (size_t k = 0; k < shown; ++k) msg += (k ? ", " : "") + std::to_string(sizes[k]);
      if (shown < sizes.size()) msg += ", ...";
      msg += ")";
      warnings.push_back(std::move(msg));
    }
  }
  return out;
}

Status export_partition_ply(const TetMesh& mesh, const PartitionData& partition,
                            const std::string& path) {
  const int n = mesh.vertex_count();
  if (static_cast<int>(partition.domain_of_vertex.size()) != n)
    return Error{path, 0, "", "partition has " +
                                  std::to_string(partition.domain_of_vertex.size()) +
                                  " vertices; the mesh has " + std::to_string(n)};
  const std::vector<std::array<int, 3>> boundary = compute_boundary_faces(mesh);

  // A fixed palette: golden-ratio hue steps, so neighbouring ids get well-separated colours.
  auto colour = [](int id) {
    const double h = std::fmod(0.1 + 0.6180339887498949 * id, 1.0) * 6.0;
    const double s = 0.65, v = 0.95;
    const int sector = static_cast<int>(h) % 6;
    const double f = h - std::floor(h);
    const double p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    double r = v, g = t, b = p;
    switch (sector) {
      case 0: r = v; g = t; b = p; break;
      case 1: r = q; g = v; b = p; break;
      case 2: r = p; g = v; b = t; break;
      case 3: r = p; g = q; b = v; break;
      case 4: r = t; g = p; b = v; break;
      default: r = v; g = p; b = q; break;
    }
    auto c = [](double x) { return static_cast<int>(std::lround(std::clamp(x, 0.0, 1.0) * 255)); };
    return std::array<int, 3>{c(r), c(g), c(b)};
  };
  std::vector<std::array<int, 3>> palette(partition.domains.size());
  for (size_t i = 0; i < palette.size(); ++i) palette[i] = colour(static_cast<int>(i));

  std::ostringstream os;
  os.precision(17);
  os << "ply\nformat ascii 1.0\n"
     << "comment quilt partition: " << partition.domains.size() << " domains, "
     << partition.coupling_elements.size() << " coupling tets\n"
     << "element vertex " << n << "\n"
     << "property double x\nproperty double y\nproperty double z\n"
     << "property uchar red\nproperty uchar green\nproperty uchar blue\n"
     << "element face " << boundary.size() << "\n"
     << "property list uchar int vertex_indices\nend_header\n";
  for (int v = 0; v < n; ++v) {
    const int dom = partition.domain_of_vertex[v];
    const std::array<int, 3> c = (dom >= 0 && dom < static_cast<int>(palette.size()))
                                     ? palette[dom]
                                     : std::array<int, 3>{128, 128, 128};
    const auto x = mesh.rest_positions.col(v);
    os << x.x() << ' ' << x.y() << ' ' << x.z() << ' ' << c[0] << ' ' << c[1] << ' ' << c[2]
       << '\n';
  }
  for (const auto& f : boundary) os << "3 " << f[0] << ' ' << f[1] << ' ' << f[2] << '\n';
  return write_file_atomic(path, os.str());
}

}  // namespace quilt
