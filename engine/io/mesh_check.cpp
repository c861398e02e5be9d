// Tet mesh validation/repair (orientation, degeneracy, duplicates, unreferenced vertices,
// connectivity) and summary statistics.
#include "quilt/engine/io/mesh_check.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <numeric>
#include <string>

#include <Eigen/Geometry>  // cross(), used by signed_tet_volume

#include "quilt/engine/fem/tet_kernel.hpp"

namespace quilt {
namespace detail {
namespace {

Vec3 vertex(const TetMesh& m, int i) { return m.rest_positions.col(i); }

double tet_volume(const TetMesh& m, const std::array<int, 4>& t) {
  return signed_tet_volume(vertex(m, t[0]), vertex(m, t[1]), vertex(m, t[2]), vertex(m, t[3]));
}

int find_root(std::vector<int>& parent, int v) {
  while (parent[v] != v) {
    parent[v] = parent[parent[v]];  // path halving keeps the trees shallow
    v = parent[v];
  }
  return v;
}

std::string prefix(const TetMesh& m) { return m.source.empty() ? std::string() : m.source + ": "; }

std::string fmt_volume(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

}  // namespace

double zero_volume_threshold(const TetMesh& mesh) {
  if (mesh.vertex_count() == 0) return 0.0;
  const Vec3 lo = mesh.rest_positions.rowwise().minCoeff();
  const Vec3 hi = mesh.rest_positions.rowwise().maxCoeff();
  const double diag = (hi - lo).norm();
  return 1e-12 * diag * diag * diag;
}

std::optional<int> find_zero_volume_tet(const TetMesh& mesh) {
  const double eps = zero_volume_threshold(mesh);
  for (int e = 0; e < mesh.tet_count(); ++e) {
    const double v = tet_volume(mesh, mesh.tets[e]);
    // !(|v| >= eps) also catches NaN from non-finite coordinates.
    if (!(std::abs(v) >= eps) || eps == 0.0) return e;
  }
  return std::nullopt;
}

std::optional<std::pair<int, int>> find_bad_vertex_index(const TetMesh& mesh) {
  const int n = mesh.vertex_count();
  for (int e = 0; e < mesh.tet_count(); ++e)
    for (int v : mesh.tets[e])
      if (v < 0 || v >= n) return std::make_pair(e, v);
  return std::nullopt;
}

std::vector<int> tet_components(const TetMesh& mesh, int* count) {
  std::vector<int> parent(mesh.vertex_count());
  std::iota(parent.begin(), parent.end(), 0);
  for (const auto& t : mesh.tets) {
    const int r0 = find_root(parent, t[0]);
    for (int k = 1; k < 4; ++k) {
      const int r = find_root(parent, t[k]);
      if (r != r0) parent[r] = r0;
    }
  }
  std::vector<int> id_of_root(mesh.vertex_count(), -1);
  std::vector<int> piece(mesh.tet_count());
  int next = 0;
  for (int e = 0; e < mesh.tet_count(); ++e) {
    const int r = find_root(parent, mesh.tets[e][0]);
    if (id_of_root[r] < 0) id_of_root[r] = next++;
    piece[e] = id_of_root[r];
  }
  if (count) *count = next;
  return piece;
}

}  // namespace detail

Status check_and_repair_tet_mesh(TetMesh& mesh, Warnings& warnings,
                                 UnreferencedVertices unreferenced) {
  const std::string pre = detail::prefix(mesh);
  const int n = mesh.vertex_count();
  const int m = mesh.tet_count();
  if (m == 0) return Error{mesh.source, 0, "", "mesh has no tets"};
  if (!mesh.rest_positions.allFinite())
    return Error{mesh.source, 0, "", "mesh has non-finite vertex coordinates"};
  if (auto bad = detail::find_bad_vertex_index(mesh))
    return Error{mesh.source, 0, "",
                 "tet " + std::to_string(bad->first) + " (0-based) has vertex index " +
                     std::to_string(bad->second) + " out of range [0, " + std::to_string(n) +
                     ")"};
  // Unreferenced vertices are dropped: with no mass and no stiffness they make every implicit
  // matrix singular (the full-space and static solves then fail or, before this repair, wrote
  // outside the matrix). The kept vertices' file indices stay in mesh.source_vertex, so
  // index-based annotations made for the file (label files) still find their vertices.
  {
    std::vector<int> new_index(n, -1);
    for (const auto& t : mesh.tets)
      for (int v : t) new_index[v] = 0;
    std::vector<int> unref;
    for (int i = 0; i < n; ++i)
      if (new_index[i] < 0) unref.push_back(i);
    if (!unref.empty()) {
      if (unref.size() == static_cast<size_t>(n))
        return Error{mesh.source, 0, "", "mesh has no tets"};
      std::string list;
      for (size_t k = 0; k < std::min<size_t>(unref.size(), 10); ++k)
        list += (k ? ", " : "") + std::to_string(unref[k]);
      if (unref.size() > 10) list += ", ...";
      if (unreferenced == UnreferencedVertices::Refuse)
        return Error{mesh.source, 0, "",
                     std::to_string(unref.size()) + " vertices are used by no tet (0-based): " + list +
                         "; they would have no mass and no stiffness"};
      warnings.push_back(pre + "dropped " + std::to_string(unref.size()) +
                         " unreferenced vertices (used by no tet; 0-based in the file): " + list);
      std::vector<int> source = mesh.source_vertex;
      if (source.empty()) {
        source.resize(n);
        std::iota(source.begin(), source.end(), 0);
        mesh.source_vertex_count = n;
      }
      Mat3X kept(3, n - static_cast<int>(unref.size()));
      std::vector<int> kept_source(kept.cols());
      int next = 0;
      for (int i = 0; i < n; ++i)
        if (new_index[i] == 0) {
          kept.col(next) = mesh.rest_positions.col(i);
          kept_source[next] = source[i];
          new_index[i] = next++;
        }
      for (auto& t : mesh.tets)
        for (int& v : t) v = new_index[v];
      mesh.rest_positions = std::move(kept);
      mesh.source_vertex = std::move(kept_source);
    }
  }

  if (auto z = detail::find_zero_volume_tet(mesh)) {
    const double v = detail::tet_volume(mesh, mesh.tets[*z]);
    return Error{mesh.source, 0, "",
                 "tet " + std::to_string(*z) + " (0-based) has zero volume (|V| = " +
                     detail::fmt_volume(std::abs(v)) + " < " +
                     detail::fmt_volume(detail::zero_volume_threshold(mesh)) +
                     " = 1e-12 * bbox_diag^3)"};
  }

  // Orientation: swapping two vertices flips the sign of the volume and nothing else.
  int flipped = 0;
  for (auto& t : mesh.tets) {
    if (detail::tet_volume(mesh, t) < 0.0) {
      std::swap(t[2], t[3]);
      ++flipped;
    }
  }
  if (flipped > 0)
    warnings.push_back(pre + "reoriented " + std::to_string(flipped) + " of " +
                       std::to_string(m) +
                       " tets that were negatively oriented (swapped their last two vertices)");

  int pieces = 0;
  const std::vector<int> piece = detail::tet_components(mesh, &pieces);
  if (pieces > 1) {
    std::vector<int> sizes(pieces, 0);
    for (int p : piece) ++sizes[p];
    std::sort(sizes.begin(), sizes.end(), std::greater<>());
    std::string s = pre + "mesh has " + std::to_string(pieces) +
                    " disconnected pieces (tets per piece: ";
    for (int k = 0; k < std::min(pieces, 10); ++k) s += (k ? ", " : "") + std::to_string(sizes[k]);
    if (pieces > 10) s += ", ...";
    warnings.push_back(s + ")");
  }

  // Duplicates: compare sorted vertex quadruples.
  std::vector<std::pair<std::array<int, 4>, int>> keys(m);
  for (int e = 0; e < m; ++e) {
    keys[e].first = mesh.tets[e];
    std::sort(keys[e].first.begin(), keys[e].first.end());
    keys[e].second = e;
  }
  std::sort(keys.begin(), keys.end());
  int dups = 0;
  int first_a = -1, first_b = -1;
  for (int k = 1; k < m; ++k) {
    if (keys[k].first == keys[k - 1].first) {
      if (dups == 0) {
        first_a = keys[k - 1].second;
        first_b = keys[k].second;
      }
      ++dups;
    }
  }
  if (dups > 0)
    warnings.push_back(pre + std::to_string(dups) +
                       " duplicate tets (same four vertices, kept), first: tet " +
                       std::to_string(first_b) + " duplicates tet " + std::to_string(first_a));
  return Ok{};
}

MeshStats compute_mesh_stats(const TetMesh& mesh) {
  MeshStats s;
  s.vertices = mesh.vertex_count();
  s.tets = mesh.tet_count();
  if (s.vertices > 0) {
    s.bbox_min = mesh.rest_positions.rowwise().minCoeff();
    s.bbox_max = mesh.rest_positions.rowwise().maxCoeff();
  }
  std::vector<char> used(s.vertices, 0);
  s.min_volume = s.tets > 0 ? std::numeric_limits<double>::infinity() : 0.0;
  for (const auto& t : mesh.tets) {
    for (int v : t) used[v] = 1;
    const double v = detail::tet_volume(mesh, t);
    s.min_volume = std::min(s.min_volume, v);
    s.total_volume += v;
  }
  s.unreferenced = static_cast<int>(std::count(used.begin(), used.end(), 0));
  detail::tet_components(mesh, &s.components);

  // Boundary faces are the sorted vertex triples that occur exactly once.
  std::vector<std::array<int, 3>> faces;
  faces.reserve(4 * mesh.tets.size());
  for (const auto& t : mesh.tets) {
    std::array<int, 4> q = t;
    std::sort(q.begin(), q.end());
    faces.push_back({q[1], q[2], q[3]});
    faces.push_back({q[0], q[2], q[3]});
    faces.push_back({q[0], q[1], q[3]});
    faces.push_back({q[0], q[1], q[2]});
  }
  std::sort(faces.begin(), faces.end());
  for (size_t i = 0; i < faces.size();) {
    size_t j = i + 1;
    while (j < faces.size() && faces[j] == faces[i]) ++j;
    if (j - i == 1) ++s.boundary_faces;
    i = j;
  }
  return s;
}

}  // namespace quilt
