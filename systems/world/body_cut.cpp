#include "systems/world/body_cut.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <numeric>
#include <set>

#include "quilt/components/basis.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/probe.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/surface_embedding.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/boundary_faces.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/world_settings.hpp"
#include "systems/bake/basis_construction.hpp"
#include "systems/step/contact_detection.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/subspace_body.hpp"
#include "systems/world/body_builders.hpp"

namespace quilt {
namespace {

using Face = std::array<int, 3>;

Face sorted_face(const std::array<int, 4>& t, int skip) {
  Face f;
  for (int a = 0, i = 0; a < 4; ++a)
    if (a != skip) f[i++] = t[a];
  std::sort(f.begin(), f.end());
  return f;
}

struct Sets {
  std::vector<int> parent;
  explicit Sets(int n) : parent(static_cast<std::size_t>(n)) { std::iota(parent.begin(), parent.end(), 0); }
  int find(int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  }
  void unite(int a, int b) {
    a = find(a), b = find(b);
    if (a != b) parent[std::max(a, b)] = std::min(a, b);
  }
};

}  // namespace

Result<CutResult> cut_body(Registry& registry, Entity body, const Vec3& point, const Vec3& normal_in, double radius) {
  auto refuse = [](const std::string& why) { return Error{"", 0, "cut", why}; };
  if (!point.allFinite() || !normal_in.allFinite() || !(normal_in.norm() > 0.0))
    return refuse("the point must be finite and the normal finite and non-zero");
  if (!(radius >= 0.0) || !std::isfinite(radius)) return refuse("the radius must be finite and >= 0 (0: the whole plane)");
  SubspaceModel* model = registry.try_get<SubspaceModel>(body);
  const Partition* part_c = registry.try_get<Partition>(body);
  if (!model || !part_c || !model->body_vertex.empty())
    return refuse("only a body with full-space domains can be cut ([[body.full_space]], methods subspace and multidomain)");
  const PartitionData& part = *part_c->data;
  if (std::none_of(part.domains.begin(), part.domains.end(), [](const DomainInfo& d) { return d.full_space; }))
    return refuse("the body has no full-space domain; cuts act in full-space domains ([[body.full_space]])");
  const Vec3 normal = normal_in.normalized();
  TetMesh& mesh = registry.get<TetMesh>(body);
  const int n = mesh.vertex_count();

  // Where everything is now (the step keeps only some vertices current).
  FullSpaceState now = registry.get<FullSpaceState>(body);
  reconstruct_body(registry, *model, nullptr, now);
  auto centroid = [&](int t) {
    Vec3 c = Vec3::Zero();
    for (int v : mesh.tets[t]) c += now.x.segment<3>(3 * v);
    return Vec3(0.25 * c);
  };
  auto own_domain = [&](int t) {  // the domain whose own element t is, or −1 for a coupling tet
    const auto& tet = mesh.tets[t];
    const int d = part.domain_of_vertex[tet[0]];
    for (int v : tet)
      if (part.domain_of_vertex[v] != d) return -1;
    return d;
  };

  // The region: the full-space domain owning the tet nearest the point.
  int nearest = -1;
  double best = INFINITY;
  for (int t = 0; t < mesh.tet_count(); ++t)
    if (const double d2 = (centroid(t) - point).squaredNorm(); d2 < best) best = d2, nearest = t;
  if (nearest < 0) return refuse("the body has no tets");
  const int region = own_domain(nearest);
  if (region < 0 || !part.domains[region].full_space) {
    int d = region >= 0 ? region : part.domain_of_vertex[mesh.tets[nearest][0]];
    for (int v : mesh.tets[nearest])
      if (!part.domains[part.domain_of_vertex[v]].full_space) d = part.domain_of_vertex[v];
    return refuse("the point lies in domain " + std::to_string(d) +
                  ", which is simulated in a subspace; cuts act in full-space domains ([[body.full_space]])");
  }
  auto touches_region = [&](int t) {
    for (int v : mesh.tets[t])
      if (part.domain_of_vertex[v] == region) return true;
    return false;
  };

  // Faces shared by two tets, and which of them the disc parts.
  std::vector<std::pair<Face, int>> faces;
  faces.reserve(4 * mesh.tets.size());
  for (int t = 0; t < mesh.tet_count(); ++t)
    for (int a = 0; a < 4; ++a) faces.emplace_back(sorted_face(mesh.tets[t], a), t);
  std::sort(faces.begin(), faces.end());
  std::set<Face> separated;
  std::set<int> refused_domains;
  for (std::size_t i = 0; i + 1 < faces.size(); ++i) {
    if (faces[i].first != faces[i + 1].first) continue;
    const int t1 = faces[i].second, t2 = faces[i + 1].second;
    ++i;
    if (!touches_region(t1) && !touches_region(t2)) continue;  // elsewhere: the cut acts on its region only
    const bool side1 = normal.dot(centroid(t1) - point) >= 0.0, side2 = normal.dot(centroid(t2) - point) >= 0.0;
    if (side1 == side2) continue;
    if (radius > 0.0) {
      Vec3 fc = Vec3::Zero();
      for (int v : faces[i].first) fc += now.x.segment<3>(3 * v);
      const Vec3 r = fc / 3.0 - point;
      if ((r - normal * normal.dot(r)).norm() > radius) continue;
    }
    if (own_domain(t1) == region && own_domain(t2) == region) {
      separated.insert(faces[i].first);
      continue;
    }
    for (int t : {t1, t2})
      for (int v : mesh.tets[t])
        if (!part.domains[part.domain_of_vertex[v]].full_space) refused_domains.insert(part.domain_of_vertex[v]);
  }
  if (!refused_domains.empty()) {
    std::string names;
    for (int d : refused_domains) names += (names.empty() ? "" : ", ") + std::to_string(d);
    return refuse("the cut would part tets of subspace domain" + std::string(refused_domains.size() > 1 ? "s " : " ") + names +
                  " (a subspace basis spans the uncut mesh only); move the cut inside full-space domain " +
                  std::to_string(region) + " or widen it");
  }
  CutResult result;
  result.domain = region;
  if (separated.empty()) {
    result.warning = "the cut separates no face of full-space domain " + std::to_string(region) + "; nothing changed";
    return result;
  }
  result.separated_faces = static_cast<int>(separated.size());

  // Split each vertex on a separated face into one copy per group of its tets still joined by
  // faces through it; the group holding its lowest tet keeps the vertex.
  std::map<int, std::vector<int>> tets_of;  // vertex → incident tets, ascending
  for (const Face& f : separated)
    for (int v : f) tets_of[v];
  for (int t = 0; t < mesh.tet_count(); ++t)
    for (int v : mesh.tets[t])
      if (auto it = tets_of.find(v); it != tets_of.end()) it->second.push_back(t);
  std::vector<std::array<int, 4>> tets = mesh.tets;  // the cut mesh, committed once it is allowed
  std::vector<std::array<int, 2>> copies;  // (original, copy)
  int next = n;
  for (const auto& [v, incident] : tets_of) {
    Sets groups(static_cast<int>(incident.size()));
    for (std::size_t a = 0; a < incident.size(); ++a)
      for (std::size_t b = a + 1; b < incident.size(); ++b) {
        // Tets sharing a face through v (three common vertices) stay together unless it is cut.
        Face common{};
        int k = 0;
        for (int x : mesh.tets[incident[a]])
          if (std::find(mesh.tets[incident[b]].begin(), mesh.tets[incident[b]].end(), x) != mesh.tets[incident[b]].end() && k < 3)
            common[k++] = x;
        if (k != 3) continue;
        std::sort(common.begin(), common.end());
        if (!separated.count(common)) groups.unite(static_cast<int>(a), static_cast<int>(b));
      }
    std::map<int, int> copy_of_group;  // group root → vertex id
    for (std::size_t a = 0; a < incident.size(); ++a) {
      const int g = groups.find(static_cast<int>(a));
      if (g == 0) continue;  // the first tet's group keeps v
      auto [it, fresh] = copy_of_group.try_emplace(g, next);
      if (fresh) copies.push_back({v, next++});
      for (int& x : tets[incident[a]])
        if (x == v) x = it->second;
    }
  }
  result.new_vertices = static_cast<int>(copies.size());
  const int n2 = next;
  {
    // The paper's rule: a subspace domain must stay in one piece (its frame and basis move the
    // uncut mesh). A cut that parts the body across one — the full-space domain does not
    // separate its two sides — is refused.
    Sets pieces(n2);
    for (const auto& t : tets) pieces.unite(t[0], t[1]), pieces.unite(t[0], t[2]), pieces.unite(t[0], t[3]);
    std::string split;
    for (int d = 0; d < part.domain_count(); ++d) {
      if (part.domains[d].full_space || part.domains[d].vertices.empty()) continue;
      const int root = pieces.find(part.domains[d].vertices.front());
      for (int v : part.domains[d].vertices)
        if (pieces.find(v) != root) {
          split += (split.empty() ? "" : ", ") + std::to_string(d);
          break;
        }
    }
    if (!split.empty())
      return refuse("the cut would leave subspace domain" + std::string(split.find(',') != std::string::npos ? "s " : " ") +
                    split + " in two pieces (a subspace basis moves the uncut mesh); cut where full-space domain " +
                    std::to_string(region) + " separates the domains on its two sides");
  }
  mesh.tets = std::move(tets);

  // Mesh, masses, pins, state.
  mesh.rest_positions.conservativeResize(3, n2);
  for (const auto& [v, c] : copies) mesh.rest_positions.col(c) = mesh.rest_positions.col(v);
  if (!mesh.source_vertex.empty()) {
    mesh.source_vertex.resize(static_cast<std::size_t>(n2));
    for (const auto& [v, c] : copies) mesh.source_vertex[c] = mesh.source_vertex[v];
  }
  FemModel& fem = registry.get<FemModel>(body);
  const Material material = fem.assembly->material;
  fem.assembly = make_fem_assembly(mesh, material);
  fem.vertex_mass = compute_lumped_masses(mesh, material.density);
  Pins& pins = registry.get<Pins>(body);
  {
    std::vector<char> pinned = pins.is_pinned;
    pinned.resize(static_cast<std::size_t>(n2), 0);
    for (const auto& [v, c] : copies) pinned[c] = pinned[v];
    Mat3X targets = mesh.rest_positions;  // pins hold their targets; copies the original's
    for (std::size_t p = 0; p < pins.vertices.size(); ++p) targets.col(pins.vertices[p]) = pins.targets.col(p);
    for (const auto& [v, c] : copies) targets.col(c) = targets.col(v);
    pins = make_pins(targets, std::move(pinned));
  }
  now.x.conservativeResize(3 * n2);
  now.v.conservativeResize(3 * n2);
  for (const auto& [v, c] : copies) {
    now.x.segment<3>(3 * c) = now.x.segment<3>(3 * v);
    now.v.segment<3>(3 * c) = now.v.segment<3>(3 * v);
  }
  FullSpaceState& state = registry.get<FullSpaceState>(body);
  state = now;
  StepForces& forces = registry.get<StepForces>(body);
  forces.external = VecX::Zero(3 * n2);
  forces.contacts.clear();

  // The partition: the copies join the cut domain; every tet keeps its domain set.
  auto data = std::make_shared<PartitionData>(part);
  data->domain_of_vertex.resize(static_cast<std::size_t>(n2), region);
  data->local_index.resize(static_cast<std::size_t>(n2), 0);
  DomainInfo& cut_domain = data->domains[region];
  for (const auto& [v, c] : copies) {
    data->local_index[c] = static_cast<int>(cut_domain.vertices.size());
    cut_domain.vertices.push_back(c);
  }
  {
    Sets pieces(n2);
    for (int e : cut_domain.elements) {
      const auto& t = mesh.tets[e];
      pieces.unite(t[0], t[1]), pieces.unite(t[0], t[2]), pieces.unite(t[0], t[3]);
    }
    std::set<int> roots;
    for (int v : cut_domain.vertices) roots.insert(pieces.find(v));
    cut_domain.pieces = static_cast<int>(roots.size());
  }
  {
    Sets pieces(n2);
    for (const auto& t : mesh.tets) pieces.unite(t[0], t[1]), pieces.unite(t[0], t[2]), pieces.unite(t[0], t[3]);
    std::map<int, int> size;
    for (int v = 0; v < n2; ++v) ++size[pieces.find(v)];
    for (const auto& [root, count] : size) result.pieces.push_back(count);
    std::sort(result.pieces.begin(), result.pieces.end(), std::greater<int>());
  }

  // The cut domain's basis over its new vertices and masses.
  const DomainBasis cut_basis = full_space_domain_basis(cut_domain.vertices, fem.vertex_mass, pins.is_pinned);
  const BasisData* basis = cut_basis.basis.get();
  const int nd = static_cast<int>(cut_domain.vertices.size());
  const Entity region_entity = model->domains[region];
  registry.get<Basis>(region_entity) = Basis{cut_basis.basis};
  registry.get<SandwichTerms>(region_entity) = SandwichTerms{cut_basis.sandwich};

  // Surfaces and proxies over the new mesh (the cut faces are boundary faces now).
  RenderSurface& surf = registry.get<RenderSurface>(body);
  if (!surf.embedding) {
    fill_boundary_surface(mesh, data.get(), {}, surf);
  } else {
    // An embedded skin rides its tets, whose corners are now the right copies; it draws no cut faces.
    std::vector<char> used(static_cast<std::size_t>(n2), 0);
    for (int t : surf.embedding->tet)
      if (t >= 0)
        for (int v : mesh.tets[static_cast<std::size_t>(t)]) used[v] = 1;
    surf.vertices.clear();
    for (int v = 0; v < n2; ++v)
      if (used[v]) surf.vertices.push_back(v);
    result.warning = "the embedded render surface draws no cut faces";
  }
  if (ContactProxies* cp = registry.try_get<ContactProxies>(body)) {
    const bool enabled = !cp->vertices.empty();
    // An attached vertex's copies stay attached to the same anchor: its spring is shared among
    // them by their new masses, so the piece on each side keeps its share of the hold and the
    // total stays the original's.
    {
      std::map<int, std::vector<int>> copies_of;  // original → its copies
      for (const auto& [v, c] : copies) copies_of[v].push_back(c);
      const std::size_t before = cp->attached.size();
      for (std::size_t a = 0; a < before; ++a) {
        const auto it = copies_of.find(cp->attached[a].vertex);
        if (it == copies_of.end()) continue;
        double total = fem.vertex_mass[cp->attached[a].vertex];
        for (int c : it->second) total += fem.vertex_mass[c];
        const double k = cp->attached[a].stiffness;
        for (int c : it->second) {
          AttachedVertex copy = cp->attached[a];
          copy.vertex = c;
          copy.stiffness = k * fem.vertex_mass[c] / total;
          cp->attached.push_back(copy);
        }
        cp->attached[a].stiffness = k * fem.vertex_mass[cp->attached[a].vertex] / total;
      }
    }
    std::vector<char> attached(static_cast<std::size_t>(n2), 0);
    for (const AttachedVertex& av : cp->attached) attached[av.vertex] = 1;
    cp->vertices.clear();
    for (auto& g : cp->by_domain) g.clear();
    std::vector<char> on(static_cast<std::size_t>(n2), 0);
    for (const auto& f : compute_boundary_faces(mesh))
      for (int v : f) on[v] = 1;
    for (int v = 0; v < n2 && enabled; ++v)
      if (on[v] && !pins.is_pinned[v] && !attached[v]) {
        cp->by_domain[static_cast<std::size_t>(data->domain_of_vertex[v])].push_back(static_cast<int>(cp->vertices.size()));
        cp->vertices.push_back(v);
      }
    forces.contacts.reserve(reserved_contacts(*cp));
  }

  // The model over the new vertices; every domain but the cut one keeps its state.
  std::vector<RigidFrame> frames;
  std::vector<ReducedState> reduced;
  for (Entity de : model->domains) {
    frames.push_back(registry.get<RigidFrame>(de));
    reduced.push_back(registry.get<ReducedState>(de));
  }
  const auto cubature = model->cubature;
  const bool asymmetric = model->asymmetric;
  const ReconstructMode reconstruct = model->reconstruct;
  SubspaceBodyInputs in;
  in.method = registry.get<Body>(body).method;
  in.assembly = fem.assembly;
  in.partition = data;
  in.vertex_mass = fem.vertex_mass;
  in.spring_stiffness = model->spring_stiffness;
  in.domains = model->domains;
  in.newton_iterations = model->newton_iterations;
  in.read_vertices = read_vertices(registry, body, n2, reconstruct);
  registry.emplace<Partition>(body, Partition{data});
  make_subspace_body(registry, body, in, registry.context<WorldSettings>());
  model = &registry.get<SubspaceModel>(body);
  model->cubature = cubature;  // the cut domain and every group touching it have no rule
  if (asymmetric) model->asymmetric = true;
  for (std::size_t i = 0; i < model->domains.size(); ++i) {
    if (static_cast<int>(i) == region) continue;
    registry.get<RigidFrame>(model->domains[i]) = frames[i];
    registry.get<ReducedState>(model->domains[i]) = reduced[i];
  }
  // The cut domain from the positions and velocities: q = M^(1/2)(x − X̄), q̇ = M^(1/2) v.
  ReducedState& rs = registry.get<ReducedState>(region_entity);
  rs.q.setZero(basis->U.cols());
  rs.qd.setZero(basis->U.cols());
  for (int k = 0, j = 0; k < nd; ++k) {
    const int v = cut_domain.vertices[k];
    if (pins.is_pinned[v]) continue;
    const double w = std::sqrt(fem.vertex_mass[v]);
    for (int a = 0; a < 3; ++a, ++j) {
      rs.q[j] = w * (now.x[3 * v + a] - mesh.rest_positions(a, v));
      rs.qd[j] = w * now.v[3 * v + a];
    }
  }
  // make_subspace_body left every domain's local positions at rest: bring them to the kept state.
  for (DomainRef& d : gather_domains(registry, *model, *data))
    compute_local_positions(model->assembly->rest_x, *d.info, *d.basis, d.reduced->q,
                            d.forces_for(FullAccess(registry).key<DomainForces>()).local_positions);
  reconstruct_body(registry, *model, nullptr, state);
  return result;
}

}  // namespace quilt
