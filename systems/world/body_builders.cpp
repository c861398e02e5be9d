// The body builders (body_builders.hpp): World::create's stages, one per function.
#include "systems/world/body_builders.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>

#include "quilt/components/basis.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/domain.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/full_space_workspace.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/probe.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/engine/fem/boundary_faces.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/engine/fixed_step_clock.hpp"
#include "quilt/engine/io/bake_cache.hpp"
#include "quilt/engine/io/mesh_check.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/engine/io/surface_io.hpp"
#include "quilt/engine/io/tetrahedralize.hpp"
#include "quilt/engine/fem/surface_embedding.hpp"
#include "quilt/components/surface_embedding.hpp"
#include "quilt/engine/math/euler.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/schedule/scheduler.hpp"
#include "systems/bake/body_bake.hpp"
#include "systems/step/contact_detection.hpp"
#include "systems/bake/cubature_bake.hpp"
#include "quilt/engine/io/cubature_cache.hpp"
#include "quilt/engine/util/hash.hpp"
#include "systems/bake/partition.hpp"
#include "systems/bake/spring_split.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/world/reduced_training.hpp"
#include "systems/step/subspace_body.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/engine/contact/rigid_world.hpp"
#include "quilt/engine/io/load_limits.hpp"

namespace quilt {

namespace {

Result<TetMesh> make_mesh(const MeshSource& src, const std::string& bake_dir, const LoadLimits& limits,
                          Warnings& warnings) {
  if (src.surface) {
    // A triangle surface: tetrahedralized by tetgen, cached next to the other bakes.
    auto surface = load_surface_mesh(src.path, warnings);
    if (!surface.ok()) return surface.error();
    TetrahedralizeSettings ts;
    ts.max_radius_edge = src.max_radius_edge;
    ts.min_dihedral_deg = src.min_dihedral_deg;
    ts.max_volume = src.max_volume;
    const std::string cache = bake_dir.empty() ? "" : (std::filesystem::path(bake_dir) / "tetgen").string();
    return tetrahedralize_surface(surface.value(), ts, cache, warnings);
  }
  if (src.tets) {
    TetMesh m = *src.tets;
    auto st = check_and_repair_tet_mesh(m, warnings, UnreferencedVertices::Refuse);
    if (!st.ok()) return st.error();
    return m;
  }
  if (!src.generated_box) return load_tet_mesh(src.path, warnings, limits);
  if (const std::string big = box_cells_too_large(src.box_cells[0], src.box_cells[1], src.box_cells[2], limits);
      !big.empty())
    return Error{"", 0, "", "mesh cells " + big};
  TetMesh m = make_box_tet_mesh(src.box_size, src.box_cells[0], src.box_cells[1], src.box_cells[2]);
  m.rest_positions.colwise() += src.box_origin;
  auto st = check_and_repair_tet_mesh(m, warnings);
  if (!st.ok()) return st.error();
  return m;
}

// Method springs: the vertex partition, made element-based with duplicated interface vertices
// (systems/bake/spring_split), and bases for the split domains from the uncut body's modes.
// Not cached: a baseline, baked on each load.
Result<std::vector<DomainBasis>> bake_spring_body(const TetMesh& m, const BodyDesc& desc, const FemModel& fem,
                                                  const Pins& pins, Warnings& warnings, SubspaceBodyInputs& in) {
  auto vp = compute_partition(m, fem.vertex_mass, pins.is_pinned, desc.partition, warnings);
  if (!vp.ok()) return vp.error();
  SpringSplit split = make_spring_split(m, vp->domain_of_vertex);
  const VecX split_mass = compute_lumped_masses(split.mesh, desc.material.density);
  std::vector<char> split_pinned(split.body_vertex.size(), 0);
  for (std::size_t k = 0; k < split.body_vertex.size(); ++k) split_pinned[k] = pins.is_pinned[split.body_vertex[k]];
  PartitionSettings ls;
  ls.method = PartitionMethod::Labels;
  ls.label_values = split.label;
  auto sp = compute_partition(split.mesh, split_mass, split_pinned, ls, warnings);
  if (!sp.ok()) return sp.error();
  PoolSource source{&m, &fem.vertex_mass, &pins.is_pinned, &split.body_vertex};
  auto bases = build_domain_bases(split.mesh, desc.material, split_mass, split_pinned, sp.value(), desc.basis,
                                  warnings, {}, &source);
  if (!bases.ok()) return bases.error();
  in.assembly = make_fem_assembly(split.mesh, desc.material);
  in.partition = std::make_shared<const PartitionData>(std::move(sp.value()));
  in.vertex_mass = split_mass;
  in.runtime_vertex = split.primary;
  in.body_vertex = split.body_vertex;
  in.spring_pairs = split.springs;
  return bases;
}

void place_rest_shape(const BodyInitial& initial, TetMesh& mesh) {
  if (initial.scale != 1.0) mesh.rest_positions *= initial.scale;
  if (initial.rotation_deg != Vec3::Zero())
    mesh.rest_positions = euler_xyz_deg(initial.rotation_deg) * mesh.rest_positions;
  mesh.rest_positions.colwise() += initial.translation;
}

}  // namespace

Error BodyBuild::blame(Error e, const std::string& leaf) const {
  if (e.key.empty())
    e.key = key(leaf);
  else if (e.key.rfind("body.", 0) != 0 && e.key.rfind("rigid.", 0) != 0)
    e.key = key(e.key);
  if (e.file.empty()) {
    e.file = scene.path;
    // The line of the key, or of the nearest enclosing key the file names.
    for (std::string k = e.key; e.line == 0 && !k.empty();) {
      if (auto it = scene.key_lines.find(k); it != scene.key_lines.end()) {
        if (it->second < 0) {  // the key came from --set
          e.file = "--set";
          break;
        }
        e.line = it->second;
      }
      const auto dot = k.find_last_of(".[");
      k = dot == std::string::npos ? std::string() : k.substr(0, dot);
    }
  }
  return e;
}

Status build_rigid_scenery(const SceneDesc& scene, Registry& registry, Warnings& warnings, bool always) {
  if (scene.rigids.empty() && !always) return Ok{};
  auto rigid = RigidWorld::create(scene.rigids, scene.settings.gravity, warnings);
  if (!rigid.ok()) {
    Error err = rigid.error();
    if (err.file.empty()) err.file = scene.path;
    return err;
  }
  registry.set_context<RigidScenery>(RigidScenery{std::make_shared<RigidWorld>(std::move(rigid.value())), 0.0});
  return Ok{};
}

Status build_tet_mesh(BodyBuild& b) {
  auto mesh = make_mesh(b.desc.mesh, b.scene.bake_dir, b.options.limits, b.warnings);
  if (!mesh.ok()) {
    Error e = mesh.error();
    if (e.key.empty()) e.key = b.key("mesh");
    return e;
  }
  b.mesh = std::move(mesh.value());
  place_rest_shape(b.desc.initial, b.mesh);
  return Ok{};
}

Status build_fem_model(BodyBuild& b) {
  const BodyDesc& desc = b.desc;
  b.entity = b.registry.create();
  b.registry.emplace<Body>(b.entity, Body{desc.name, desc.method});
  FemModel& fem = b.registry.emplace<FemModel>(b.entity);
  fem.assembly = make_fem_assembly(b.mesh, desc.material);
  fem.vertex_mass = compute_lumped_masses(b.mesh, desc.material.density);
  fem.total_mass = fem.vertex_mass.sum();
  fem.damping = desc.damping;
  return Ok{};
}

Status build_pins_and_attachments(BodyBuild& b) {
  const BodyDesc& desc = b.desc;
  const TetMesh& m = b.mesh;
  const int n = m.vertex_count();
  std::vector<char> pinned(n, 0);
  for (std::size_t p = 0; p < desc.pins.size(); ++p) {
    if (!desc.pins[p].box_min.allFinite() || !desc.pins[p].box_max.allFinite())
      return b.blame(Error{"", 0, "", "the pin box must be finite"}, "pins[" + std::to_string(p) + "].box");
    int hits = 0;
    for (int k = 0; k < n; ++k) {
      const Vec3 x = m.rest_positions.col(k);
      if ((x.array() >= desc.pins[p].box_min.array()).all() &&
          (x.array() <= desc.pins[p].box_max.array()).all()) {
        pinned[k] = 1;
        ++hits;
      }
    }
    // A pin that holds nothing is a mistake (a box given before [body.initial] moved the body,
    // a unit slip), and the body then falls or floats where the scene meant it clamped.
    if (hits == 0)
      return b.blame(Error{"", 0, "", "the pin box contains no vertex (boxes are in world coordinates, after [body.initial])"},
                     "pins[" + std::to_string(p) + "].box");
  }
  Pins& pins = b.registry.emplace<Pins>(b.entity, make_pins(m.rest_positions, std::move(pinned)));
  // [[body.attachments]]: the attachment holding each free vertex (first box wins), or -1.
  b.attached_to.assign(static_cast<std::size_t>(n), -1);
  for (std::size_t a = 0; a < desc.attachments.size(); ++a) {
    const AttachmentDesc& ad = desc.attachments[a];
    if (!ad.box_min.allFinite() || !ad.box_max.allFinite())
      return b.blame(Error{"", 0, "", "the attachment box must be finite"}, "attachments[" + std::to_string(a) + "].box");
    int hits = 0;
    for (int v = 0; v < n; ++v) {
      const Vec3 x = m.rest_positions.col(v);
      if (pins.is_pinned[v] || b.attached_to[v] >= 0 || (x.array() < ad.box_min.array()).any() ||
          (x.array() > ad.box_max.array()).any())
        continue;
      b.attached_to[v] = static_cast<int>(a);
      ++hits;
    }
    if (hits == 0)
      b.warnings.push_back(b.scene.path + ": '" + b.key("attachments[" + std::to_string(a) +
                           "]") + "': the box contains no free vertex");
  }
  return Ok{};
}

Status build_probes_and_state(BodyBuild& b) {
  const TetMesh& m = b.mesh;
  const int n = m.vertex_count();
  Probes& probes = b.registry.emplace<Probes>(b.entity);
  const Vec3 lo = m.rest_positions.rowwise().minCoeff(), hi = m.rest_positions.rowwise().maxCoeff();
  const double diagonal = (hi - lo).norm();
  for (std::size_t p = 0; p < b.desc.probes.size(); ++p) {
    const ProbeDesc& pd = b.desc.probes[p];
    const std::string leaf = "probes[" + std::to_string(p) + "]";
    if (pd.name.empty()) return b.blame(Error{"", 0, "", "a probe needs a name"}, leaf + ".name");
    if (!pd.point.allFinite()) return b.blame(Error{"", 0, "", "point must be finite"}, leaf + ".point");
    Probe pr{pd.name, pd.point, 0};
    (m.rest_positions.colwise() - pd.point).colwise().squaredNorm().minCoeff(&pr.vertex);
    // A probe tracks the vertex nearest its point; one far from the body tracks something
    // the user did not mean (a typo in a coordinate, a point given before [body.initial]).
    const double outside = (pd.point - pd.point.cwiseMax(lo).cwiseMin(hi)).norm();
    if (outside > 0.1 * diagonal) {
      char buf[240];
      std::snprintf(buf, sizeof buf,
                    "probe \"%s\" is %.3g m outside the body's bounding box (more than 10%% of its %.3g m "
                    "diagonal); points are in world coordinates after [body.initial]",
                    pd.name.c_str(), outside, diagonal);
      return b.blame(Error{"", 0, "", buf}, leaf + ".point");
    }
    probes.list.push_back(pr);
  }
  FullSpaceState& state = b.registry.emplace<FullSpaceState>(b.entity);
  state.x = Eigen::Map<const VecX>(m.rest_positions.data(), 3 * n);
  state.v = VecX::Zero(3 * n);
  b.registry.emplace<StepForces>(b.entity).external = VecX::Zero(3 * n);
  b.registry.emplace<UserForces>(b.entity);
  {
    // Sleeping is on by default where something can come to rest on the body: a scene with
    // rigid bodies (or one built to take them).
    const RigidScenery* rs = b.registry.try_context<RigidScenery>();
    SleepState& sleep = b.registry.emplace<SleepState>(b.entity);
    sleep.settings = b.desc.sleep;
    if (b.desc.sleep_auto) sleep.settings.enabled = rs && rs->world;
  }
  if (b.desc.method == BodyMethod::Full) {
    FullSpaceWorkspace& ws = b.registry.emplace<FullSpaceWorkspace>(b.entity);
    ws.solver = SparseCholesky(b.scene.settings.linear_solver);
    init_full_space_workspace(b.registry.get<FemModel>(b.entity), b.registry.get<Pins>(b.entity), ws);
  }
  return Ok{};
}

namespace {

void add_domain_entities(BodyBuild& b, const std::vector<DomainBasis>& bases) {
  for (std::size_t d = 0; d < bases.size(); ++d) {
    const Entity de = b.registry.create();
    b.registry.emplace<Domain>(de, Domain{b.entity, static_cast<int>(d)});
    b.registry.emplace<Basis>(de, Basis{bases[d].basis});
    b.registry.emplace<SandwichTerms>(de, SandwichTerms{bases[d].sandwich});
    b.domains.push_back(de);
  }
}

}  // namespace

Status build_partition_and_bake(BodyBuild& b) {
  const BodyDesc& desc = b.desc;
  const TetMesh& m = b.mesh;
  const int n = m.vertex_count();
  const FemModel& fem = b.registry.get<FemModel>(b.entity);
  const Pins& pins = b.registry.get<Pins>(b.entity);
  if (desc.method == BodyMethod::Springs) {
    auto split = bake_spring_body(m, desc, fem, pins, b.warnings, b.springs);
    if (!split.ok()) return b.blame(split.error(), "domains");
    add_domain_entities(b, split.value());
    b.partition = b.springs.partition;
    return Ok{};
  }
  if (!desc.has_domains && desc.method == BodyMethod::Full) return Ok{};
  BodyBakeSettings bs;
  bs.partition = desc.partition;
  if (!desc.has_domains) bs.partition.method = PartitionMethod::Single;
  bs.basis = desc.basis;
  bs.cache_dir = b.scene.bake_dir;
  bs.cache_stem = desc.name;
  bs.memory = &b.options.bakes;
  bs.force = b.options.force_bake;
  if (!desc.attachments.empty()) {
    bs.basis_fixed.assign(static_cast<std::size_t>(n), 0);
    for (int v = 0; v < n; ++v) bs.basis_fixed[static_cast<std::size_t>(v)] = b.attached_to[v] >= 0;
  }
  BakeProgress progress;
  if (b.options.bake_progress)
    progress = [&](const std::string& stage, double f) { b.options.bake_progress(desc.name, stage, f); };
  auto bake = bake_body(m, desc.material, fem.vertex_mass, pins.is_pinned, bs, b.warnings, progress);
  if (!bake.ok()) return b.blame(bake.error(), "domains");
  if (!bake->from_cache && !bake->cache_note.empty()) b.warnings.push_back(bake->cache_note);
  b.registry.emplace<Partition>(b.entity, Partition{bake->partition});
  BakeReport report;
  report.from_cache = bake->from_cache;
  report.cache_note = bake->cache_note;
  report.partition_seconds = bake->partition_seconds;
  report.basis_seconds = bake->basis_seconds;
  report.bases_file = bake->cache_name;
  report.bases_key = bake->key;
  report.directory = b.scene.bake_dir;
  b.registry.emplace<BakeReport>(b.entity, std::move(report));
  add_domain_entities(b, bake->domains);
  b.partition = bake->partition;
  for (int i = 0; i < static_cast<int>(bake->partition->interfaces.size()); ++i)
    b.registry.emplace<Coupling>(b.registry.create(), Coupling{b.entity, i});
  return Ok{};
}

Status build_render_surface(BodyBuild& b) {
  const BodyDesc& desc = b.desc;
  const TetMesh& m = b.mesh;
  const int n = m.vertex_count();
  const auto& partition = b.partition;
  auto domain_of = [&](int v) {
    return partition->domain_of_vertex[b.springs.runtime_vertex.empty() ? v : b.springs.runtime_vertex[v]];
  };
  auto coupling_tet = [&](int t) {
    if (!partition || desc.method == BodyMethod::Springs) return false;
    const auto& tet = m.tets[static_cast<std::size_t>(t)];
    const int d0 = domain_of(tet[0]);
    return domain_of(tet[1]) != d0 || domain_of(tet[2]) != d0 || domain_of(tet[3]) != d0;
  };
  RenderSurface& surf = b.registry.emplace<RenderSurface>(b.entity);
  if (!desc.render_surface.empty()) {
    // A detailed surface riding the tets: each of its vertices a fixed barycentric
    // combination of its containing (or nearest) tet's vertices.
    auto skin = load_surface_mesh(desc.render_surface, b.warnings);
    if (!skin.ok()) {
      Error err = skin.error();
      err.key = b.key("surface");
      return err;
    }
    SurfaceMesh& sm = skin.value();
    TetMesh placed_frame;  // the same placement as the tets
    placed_frame.rest_positions = std::move(sm.positions);
    place_rest_shape(desc.initial, placed_frame);
    auto emb = std::make_shared<SurfaceEmbedding>(embed_points(m, placed_frame.rest_positions));
    if (emb->outside > 0)
      b.warnings.push_back(desc.render_surface + ": " + std::to_string(emb->outside) + " of " +
                           std::to_string(placed_frame.rest_positions.cols()) +
                           " surface vertices lie outside the tet mesh (up to " +
                           std::to_string(emb->max_outside_distance) + " m); they follow their nearest tet");
    std::vector<char> used(n, 0);
    for (int t : emb->tet)
      if (t >= 0)
        for (int v : m.tets[static_cast<std::size_t>(t)]) used[v] = 1;
    for (int v = 0; v < n; ++v)
      if (used[v]) surf.vertices.push_back(v);
    surf.triangles = std::move(sm.triangles);
    surf.point_count = static_cast<int>(emb->tet.size());
    if (partition) {
      for (std::size_t i = 0; i < emb->tet.size(); ++i) {
        const int t = std::max(emb->tet[i], 0);
        Eigen::Index j = 0;
        emb->weights.col(static_cast<Eigen::Index>(i)).maxCoeff(&j);
        surf.vertex_domain.push_back(domain_of(m.tets[static_cast<std::size_t>(t)][static_cast<std::size_t>(j)]));
      }
      surf.coupling_triangle.assign(surf.triangles.size(), 0);
      for (std::size_t f = 0; f < surf.triangles.size(); ++f)
        for (int v : surf.triangles[f])
          if (emb->tet[static_cast<std::size_t>(v)] >= 0 && coupling_tet(emb->tet[static_cast<std::size_t>(v)]))
            surf.coupling_triangle[f] = 1;
    }
    surf.embedding = std::move(emb);
    return Ok{};
  }
  fill_boundary_surface(m, partition.get(), b.springs.runtime_vertex, surf);
  return Ok{};
}

bool add_bases_bake(const Registry& registry, Entity body, std::map<std::string, std::string>& bakes) {
  const SubspaceModel* model = registry.try_get<SubspaceModel>(body);
  const BakeReport* report = registry.try_get<BakeReport>(body);
  if (!model || !report || report->bases_file.empty()) return false;
  std::vector<BasisData> bases;
  for (Entity de : model->domains) bases.push_back(*registry.get<Basis>(de).data);
  bakes[report->bases_file] = bake_cache_bytes(report->bases_key, bases);
  return true;
}

std::vector<int> read_vertices(const Registry& registry, Entity body, int vertex_count, ReconstructMode reconstruct) {
  std::vector<char> read(static_cast<std::size_t>(vertex_count), 0);
  for (const auto& p : registry.get<Probes>(body).list) read[p.vertex] = 1;
  // Contact proxies and attached vertices: contact_detection reads them from FullSpaceState.
  if (const ContactProxies* cp = registry.try_get<ContactProxies>(body)) {
    for (int v : cp->vertices) read[v] = 1;
    for (const AttachedVertex& av : cp->attached) read[av.vertex] = 1;
  }
  if (reconstruct != ReconstructMode::Probes)
    for (int v : registry.get<RenderSurface>(body).vertices) read[v] = 1;
  std::vector<int> out;
  for (int v = 0; v < vertex_count; ++v)
    if (read[v]) out.push_back(v);
  return out;
}

void fill_boundary_surface(const TetMesh& m, const PartitionData* partition, const std::vector<int>& runtime_vertex,
                           RenderSurface& surf) {
  const int n = m.vertex_count();
  surf = RenderSurface{};
  // Boundary faces, re-indexed over the vertices they use.
  std::vector<int> owner;
  const auto faces = compute_boundary_faces(m, &owner);
  std::vector<int> local(n, -1);
  for (const auto& f : faces)
    for (int v : f) local[v] = 0;
  for (int v = 0; v < n; ++v)
    if (local[v] == 0) {
      local[v] = static_cast<int>(surf.vertices.size());
      surf.vertices.push_back(v);
    }
  surf.point_count = static_cast<int>(surf.vertices.size());
  surf.triangles.reserve(faces.size());
  for (const auto& f : faces) surf.triangles.push_back({local[f[0]], local[f[1]], local[f[2]]});
  if (partition) {
    // Domains of the surface vertices and the faces of coupling elements (paper Fig. 4a).
    const auto& dv = partition->domain_of_vertex;
    for (int v : surf.vertices) surf.vertex_domain.push_back(dv[runtime_vertex.empty() ? v : runtime_vertex[v]]);
    surf.coupling_triangle.assign(faces.size(), 0);
    // Method springs (a runtime copy per vertex) has no coupling tets: its domains meet in springs.
    for (std::size_t f = 0; f < faces.size() && runtime_vertex.empty(); ++f) {
      const auto& tet = m.tets[static_cast<std::size_t>(owner[f])];
      surf.coupling_triangle[f] = dv[tet[1]] != dv[tet[0]] || dv[tet[2]] != dv[tet[0]] || dv[tet[3]] != dv[tet[0]];
    }
  }
}

Status build_contact_proxies(BodyBuild& b) {
  if (!b.registry.try_context<RigidScenery>()) return Ok{};
  const BodyDesc& desc = b.desc;
  const TetMesh& m = b.mesh;
  const int n = m.vertex_count();
  const Pins& pins = b.registry.get<Pins>(b.entity);
  // Contact proxies: the free boundary vertices, grouped by domain for culling.
  ContactProxies& cp = b.registry.emplace<ContactProxies>(b.entity);
  const auto faces = compute_boundary_faces(m);
  std::vector<char> on(n, 0);
  double edges = 0.0;
  for (const auto& f : faces)
    for (int a = 0; a < 3; ++a) {
      on[f[a]] = 1;
      edges += (m.rest_positions.col(f[a]) - m.rest_positions.col(f[(a + 1) % 3])).norm();
    }
  cp.mean_edge = faces.empty() ? 0.0 : edges / (3.0 * faces.size());
  cp.settings = desc.contact;
  // Automatic stiffness: a hundred times the material's over one boundary edge (E·l̄), so
  // a resting body sinks by about a hundredth of its local elastic strain. 10·E·l̄ let a
  // 2 kg box dropped 15 cm onto the hammock push sheet vertices 16.5 mm into it; 100·E·l̄,
  // 2.8 mm (tests/physics/contact_test.cpp).
  if (cp.settings.stiffness == 0.0) cp.settings.stiffness = 100.0 * desc.material.youngs_modulus * cp.mean_edge;
  cp.by_domain.resize(b.partition ? static_cast<std::size_t>(b.partition->domain_count()) : 1);
  const RigidWorld& rigid_world = *b.registry.context<RigidScenery>().world;
  for (int v = 0; v < n; ++v) {
    if (b.attached_to[v] < 0) continue;
    const AttachmentDesc& ad = desc.attachments[static_cast<std::size_t>(b.attached_to[v])];
    const int r = rigid_world.find(ad.rigid);
    const RigidPose pose = rigid_world.pose(r);
    const double k = ad.stiffness > 0.0 ? ad.stiffness : 1000.0 * desc.material.youngs_modulus * cp.mean_edge;
    cp.attached.push_back({v, r, pose.orientation.inverse() * (Vec3(m.rest_positions.col(v)) - pose.position), k,
                           ad.damping_ratio});
  }
  // Only bodies in domains solve a dynamic rigid body together with themselves; a full-space or
  // two-step body pulls it through forces applied after its own step, an explicit spring of
  // stiffness Σk on the rigid body's mass, stable only while h√(Σk/m) < 2. Beyond it the pair
  // blows up in a few dozen steps (a full-space 0.4 m bar, E = 2e5, on a 1 kg box with the
  // default stiffness: h√(Σk/m) = 159, the Newton matrix indefinite at step 21).
  if (desc.method == BodyMethod::Full || desc.method == BodyMethod::TwoStep) {
    std::vector<double> pull(static_cast<std::size_t>(rigid_world.body_count()), 0.0);
    for (const AttachedVertex& av : cp.attached) pull[static_cast<std::size_t>(av.rigid)] += av.stiffness;
    for (const AttachmentDesc& ad : desc.attachments) {
      const int r = rigid_world.find(ad.rigid);
      if (r < 0 || pull[static_cast<std::size_t>(r)] == 0.0 || !rigid_world.is_dynamic(r)) continue;
      const double ratio = b.scene.settings.dt * std::sqrt(pull[static_cast<std::size_t>(r)] / rigid_world.mass(r));
      if (ratio < 2.0) continue;
      char buf[320];
      std::snprintf(buf, sizeof buf,
                    "%s: '%s': attached to the dynamic rigid body '%s' through forces applied after the step "
                    "(method '%s'): h*sqrt(sum k / m) = %.3g >= 2, unstable; use a method in domains, which solves "
                    "the rigid body with the body, or a total attachment stiffness below %.3g N/m",
                    b.scene.path.c_str(), b.key("attachments").c_str(), ad.rigid.c_str(),
                    std::string(to_string(desc.method)).c_str(), ratio,
                    4.0 * rigid_world.mass(r) / (b.scene.settings.dt * b.scene.settings.dt));
      b.warnings.push_back(buf);
      pull[static_cast<std::size_t>(r)] = 0.0;  // once per rigid body
    }
  }
  for (int v = 0; v < n; ++v)
    if (on[v] && !pins.is_pinned[v] && b.attached_to[v] < 0 && desc.contact_enabled) {
      const int g = b.partition ? b.partition->domain_of_vertex[b.springs.runtime_vertex.empty() ? v : b.springs.runtime_vertex[v]] : 0;
      cp.by_domain[static_cast<std::size_t>(g)].push_back(static_cast<int>(cp.vertices.size()));
      cp.vertices.push_back(v);
    }
  b.registry.get<StepForces>(b.entity).contacts.reserve(reserved_contacts(cp));
  return Ok{};
}

namespace {

/// The cubature cache's key: the bases themselves and every setting the rules depend on.
std::uint64_t cubature_key(const BodyBuild& b) {
  const BodyDesc& desc = b.desc;
  Hasher hk;
  hk.value(kCubatureFormatVersion).matrix(b.mesh.rest_positions).vector(b.mesh.tets);
  hk.vector(b.registry.get<Pins>(b.entity).is_pinned);
  hk.value(static_cast<int>(desc.material.model)).value(desc.material.youngs_modulus);
  hk.value(desc.material.poisson_ratio).value(desc.material.density);
  hk.vector(b.partition->domain_of_vertex);
  for (Entity de : b.domains) hk.matrix(b.registry.get<Basis>(de).data->U);
  const auto& c = desc.cubature;
  hk.value(static_cast<int>(c.domain)).value(static_cast<int>(c.interface)).value(c.samples);
  hk.value(c.tolerance).value(training_pose_count(c, b.registry.get<SubspaceModel>(b.entity))).value(c.seed);
  hk.value(static_cast<int>(c.training)).vector(b.attached_to).value(desc.damping.alpha).value(desc.damping.beta);
  hk.value(static_cast<int>(c.fit)).value(static_cast<int>(c.linear)).value(c.min_samples);
  return hk.digest();
}

/// Training poses from the body's reduced simulation (the default) or from full space, then
/// the rules. A body the reduced simulation cannot stand in for trains in full space, saying so.
Result<CubatureData> bake_body_cubature(BodyBuild& b, const std::function<void(const std::string&, double)>& progress) {
  const CubatureSettingsDesc& s = b.desc.cubature;
  if (s.domain == DomainCubature::Exact && s.interface == InterfaceCubature::Exact) return CubatureData{};
  if (s.training == TrainingSource::FullSpace) return bake_cubature(b.registry, b.entity, s, progress);
  const int count = training_pose_count(s, b.registry.get<SubspaceModel>(b.entity));
  // The reduced steps are seconds against the fit's tens of seconds: a fifth of the bar.
  constexpr double kTrainingShare = 0.2;
  const std::string stage = "cubature: " + std::to_string(count) + " reduced training poses";
  if (progress) progress(stage, 0.0);
  const auto t0 = std::chrono::steady_clock::now();
  auto poses = reduced_training_poses(b.scene, b.desc, b.registry, b.entity, count, s.seed, [&](double f) {
    if (progress) progress(stage, kTrainingShare * f);
  });
  if (!poses.ok()) {
    b.warnings.push_back(poses.error().to_string() + "; training in full space instead");
    return bake_cubature(b.registry, b.entity, s, progress);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  auto out = fit_cubature(b.registry, b.entity, s, poses.value(), progress, kTrainingShare);
  if (out.ok()) out->training_seconds = seconds;
  return out;
}

}  // namespace

Status build_subspace_model(BodyBuild& b) {
  const BodyDesc& desc = b.desc;
  if (desc.method == BodyMethod::Full) return Ok{};
  const int n = b.mesh.vertex_count();
  const FemModel& fem = b.registry.get<FemModel>(b.entity);
  SubspaceBodyInputs in = std::move(b.springs);
  in.method = desc.method;
  if (desc.method != BodyMethod::Springs) {
    in.assembly = fem.assembly;
    in.partition = b.partition;
    in.vertex_mass = fem.vertex_mass;
  }
  in.domains = b.domains;
  in.spring_stiffness = desc.spring_stiffness;
  in.newton_iterations = desc.newton_iterations;
  in.read_vertices = read_vertices(b.registry, b.entity, n, b.scene.settings.reconstruct);
  make_subspace_body(b.registry, b.entity, in, b.scene.settings);

  // Cubature rules through their cache.
  const bool wants_cubature =
      desc.cubature.domain != DomainCubature::Exact || desc.cubature.interface != InterfaceCubature::Exact;
  // Named by its content key, like the bases: any scene with the same body and cubature
  // settings finds it.
  std::string cub_path;
  const std::uint64_t cub_key = wants_cubature ? cubature_key(b) : 0;
  const std::string cub_name = wants_cubature ? bake_file_name(desc.name, cub_key, ".qcub") : std::string();
  const auto in_memory = b.options.bakes.find(cub_name);
  const bool from_memory = wants_cubature && in_memory != b.options.bakes.end();
  if (wants_cubature && !from_memory && !b.scene.bake_dir.empty())
    cub_path = (std::filesystem::path(b.scene.bake_dir) / cub_name).string();
  if (BakeReport* report = b.registry.try_get<BakeReport>(b.entity)) report->cubature_file = cub_name;
  Result<CubatureData> cub = Error{"", 0, "", "not loaded"};
  const SubspaceModel& model = b.registry.get<SubspaceModel>(b.entity);
  if (from_memory && !b.options.force_bake) {
    cub = load_cubature_cache_bytes(in_memory->second, cub_key, cub_name);
    if (cub.ok())
      if (const std::string why = cubature_data_problem(cub.value(), model); !why.empty())
        cub = Error{cub_name, 0, "", "cubature does not fit the body: " + why};
    if (!cub.ok()) b.warnings.push_back(cub.error().to_string() + "; rebaking");
  } else if (!cub_path.empty() && !b.options.force_bake) {
    cub = load_cubature_cache(cub_path, cub_key);
    if (cub.ok())
      if (const std::string why = cubature_data_problem(cub.value(), model); !why.empty())
        cub = Error{cub_path, 0, "", "cubature does not fit the body: " + why};
    if (!cub.ok() && std::filesystem::exists(cub_path)) b.warnings.push_back(cub.error().to_string() + "; rebaking");
  }
  if (!cub.ok()) {
    std::function<void(const std::string&, double)> cub_progress;
    if (b.options.bake_progress)
      cub_progress = [&](const std::string& stage, double f) { b.options.bake_progress(desc.name, stage, f); };
    cub = bake_body_cubature(b, cub_progress);
    if (cub.ok() && !cub_path.empty()) {
      auto st = save_cubature_cache(cub_path, cub_key, cub.value());
      if (!st.ok()) b.warnings.push_back("cubature cache not written: " + st.error().to_string());
    }
  }
  if (!cub.ok()) {
    Error err = cub.error();
    err.key = b.key("cubature");
    if (err.file.empty()) err.file = b.scene.path;
    return err;
  }
  SubspaceModel& sm = b.registry.get<SubspaceModel>(b.entity);
  sm.cubature = std::make_shared<const CubatureData>(std::move(cub.value()));
  for (std::size_t g = 0; g < sm.cubature->group.size() && g < sm.groups.size(); ++g)
    if (sm.groups[g].assembly && sm.cubature->group[g].elements.empty() &&
        std::none_of(sm.groups[g].owners.begin(), sm.groups[g].owners.end(),
                     [&](int o) { return sm.partition->domains[o].full_space; }))
      b.warnings.push_back(b.scene.path + ": '" + b.key("cubature") + "': interface group " + std::to_string(g) +
                           " got an empty rule (its training forces were zero); it is evaluated exactly");
  for (std::size_t d = 0; d < sm.cubature->domain.size(); ++d)
    if (sm.cubature->domain[d].elements.empty() && !sm.domain_assembly[d]->tets.empty() && sm.modes[d] > 0 &&
        !sm.partition->domains[d].full_space)
      b.warnings.push_back(b.scene.path + ": '" + b.key("cubature") + "': domain " + std::to_string(d) +
                           " got an empty rule (its training forces were zero); it is evaluated exactly");
  // Non-uniform interface weights make A asymmetric: Cholesky no longer applies.
  if (desc.cubature.interface == InterfaceCubature::Nonuniform) sm.asymmetric = true;
  return Ok{};
}

std::string cubature_data_problem(const CubatureData& data, const SubspaceModel& model) {
  // Untrusted like any file (a valid checksum proves no accident, not good intent): every
  // index must be in range of what it indexes and no rule all zero. Finite, non-negative
  // weights the reader (load_cubature_cache_bytes) has already made sure of.
  auto rule_problem = [](const ElementRule& r, std::size_t items, int rows) -> std::string {
    if (static_cast<Eigen::Index>(r.elements.size()) != r.weights.size()) return "element and weight counts differ";
    for (int e : r.elements)
      if (e < 0 || static_cast<std::size_t>(e) >= items)
        return "element " + std::to_string(e) + " is out of range (" + std::to_string(items) + " elements)";
    if (!r.elements.empty() && !(r.weights.sum() > 0.0)) return "every weight is zero";
    if (!std::isfinite(r.training_error)) return "non-finite training error";
    if (!r.component_weights.empty()) {
      if (static_cast<int>(r.row_component.size()) != rows)
        return std::to_string(r.row_component.size()) + " row components for " + std::to_string(rows) + " rows";
      for (const VecX& w : r.component_weights)
        if (w.size() != r.weights.size()) return "a component weight set of another size";
      for (int c : r.row_component)
        if (c < 0 || static_cast<std::size_t>(c) >= r.component_weights.size()) return "row component out of range";
    }
    return {};
  };
  if (!data.domain.empty() && data.domain.size() != model.domain_assembly.size())
    return std::to_string(data.domain.size()) + " domain rules for " + std::to_string(model.domain_assembly.size()) + " domains";
  if (!data.group.empty() && data.group.size() != model.groups.size())
    return std::to_string(data.group.size()) + " group rules for " + std::to_string(model.groups.size()) + " coupling groups";
  for (std::size_t d = 0; d < data.domain.size(); ++d) {
    if (!data.domain[d].component_weights.empty()) return "domain " + std::to_string(d) + ": a domain rule has one weight set";
    const Eigen::Index order = data.domain[d].linear_correction.rows();
    if (order != 0 && (order != model.modes[d] || data.domain[d].elements.empty()))
      return "domain " + std::to_string(d) + ": a linear correction of order " + std::to_string(order) + " for " +
             std::to_string(model.modes[d]) + " modes" + (data.domain[d].elements.empty() ? " and no rule" : "");
    const std::size_t items = model.domain_assembly[d] ? model.domain_assembly[d]->tets.size() : 0;
    if (const std::string why = rule_problem(data.domain[d], items, 0); !why.empty())
      return "domain " + std::to_string(d) + ": " + why;
  }
  for (std::size_t g = 0; g < data.group.size(); ++g)
    if (data.group[g].linear_correction.size() != 0) return "coupling group " + std::to_string(g) + ": a group rule has no linear correction";
  for (std::size_t g = 0; g < data.group.size(); ++g)
    if (const std::string why = rule_problem(data.group[g], model.groups[g].elements.size(), model.groups[g].dimension);
        !why.empty())
      return "coupling group " + std::to_string(g) + ": " + why;
  return {};
}

void apply_initial_velocity(World& world, BodyId body, const BodyInitial& init) {
  if (init.velocity == Vec3::Zero() && init.angular_velocity == Vec3::Zero()) return;
  Registry& registry = world.registry();
  const Entity e = world.entity(body);
  const VecX& mass = registry.get<FemModel>(e).vertex_mass;
  const auto& pinned = registry.get<Pins>(e).is_pinned;
  const VecX x = registry.get<FullSpaceState>(e).x;
  Vec3 c = Vec3::Zero();
  double total = 0.0;
  for (Eigen::Index k = 0; k < mass.size(); ++k)
    if (!pinned[k]) {
      c += mass[k] * x.segment<3>(3 * k);
      total += mass[k];
    }
  if (total > 0.0) c /= total;
  VecX v = VecX::Zero(x.size());
  for (Eigen::Index k = 0; k < mass.size(); ++k)
    if (!pinned[k]) v.segment<3>(3 * k) = init.velocity + init.angular_velocity.cross(x.segment<3>(3 * k) - c);
  (void)world.set_state(body, x, v);  // sizes and finiteness hold: x is the body's own
}

Status build_body(BodyBuild& b) {
  using Builder = Status (*)(BodyBuild&);
  static constexpr Builder kBuilders[] = {
      build_tet_mesh,         build_fem_model,          build_pins_and_attachments,
      build_probes_and_state, build_partition_and_bake, build_render_surface,
      build_contact_proxies,  build_subspace_model,
  };
  for (Builder build : kBuilders)
    if (auto st = build(b); !st.ok()) {
      destroy_body_entities(b.registry, b.entity);
      return st;
    }
  b.registry.emplace<TetMesh>(b.entity, std::move(b.mesh));
  return Ok{};
}

void destroy_body_entities(Registry& registry, Entity body) {
  if (!registry.alive(body)) return;
  std::vector<Entity> doomed;  // collected first: destroying while viewing would skip entities
  registry.view<const Domain>().each([&](Entity e, const Domain& d) {
    if (d.body == body) doomed.push_back(e);
  });
  registry.view<const Coupling>().each([&](Entity e, const Coupling& c) {
    if (c.body == body) doomed.push_back(e);
  });
  for (Entity e : doomed) registry.destroy(e);
  registry.destroy(body);
}

}  // namespace quilt
