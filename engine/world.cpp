// World: builds the registry and the scheduler from a SceneDesc and steps them.
#include "quilt/world.hpp"

#include <algorithm>
#include <filesystem>
#include <limits>

#include "components/basis.hpp"
#include "components/body.hpp"
#include "components/domain.hpp"
#include "components/partition.hpp"
#include "components/sandwich_terms.hpp"
#include "components/fem_model.hpp"
#include "components/full_space_state.hpp"
#include "components/full_space_workspace.hpp"
#include "components/pins.hpp"
#include "components/probe.hpp"
#include "components/render_surface.hpp"
#include "engine/render/boundary_faces.hpp"
#include "components/step_forces.hpp"
#include "components/tet_mesh.hpp"
#include "engine/ecs/registry.hpp"
#include "engine/fem/box_mesh.hpp"
#include "engine/fixed_step_clock.hpp"
#include "engine/io/mesh_check.hpp"
#include "engine/io/mesh_io.hpp"
#include "engine/io/surface_io.hpp"
#include "engine/io/tetrahedralize.hpp"
#include "engine/fem/surface_embedding.hpp"
#include "components/surface_embedding.hpp"
#include "engine/math/euler.hpp"
#include "engine/io/scene_toml.hpp"
#include "engine/schedule/scheduler.hpp"
#include "systems/bake/body_bake.hpp"
#include "systems/bake/cubature_bake.hpp"
#include "engine/io/cubature_cache.hpp"
#include "engine/util/hash.hpp"
#include "systems/bake/partition.hpp"
#include "systems/bake/spring_split.hpp"
#include "systems/pipeline.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/subspace_body.hpp"
#include "components/rigid_frame.hpp"
#include "components/reduced_state.hpp"
#include "components/subspace_model.hpp"
#include "components/unified_system.hpp"
#include "components/contact.hpp"
#include "engine/contact/rigid_world.hpp"

namespace quilt {

struct World::Impl {
  Registry registry;
  Scheduler scheduler;
  std::vector<Entity> bodies;
  std::vector<std::string> names;
  WorldSettings settings;
  SceneDesc scene;
  FixedStepClock clock{1.0 / 60.0, 4};
  double alpha = 0.0;
  double time = 0.0;
  WorldStats stats;
  // Step-start state, restored when a step fails.
  struct Snapshot {
    FullSpaceState full;
    std::vector<RigidFrame> frames;
    std::vector<ReducedState> reduced;
  };
  std::vector<Snapshot> snapshot;

  const SubspaceModel* subspace(BodyId b) const { return registry.try_get<SubspaceModel>(bodies.at(b)); }
};

World::World() : impl_(std::make_unique<Impl>()) {}
World::~World() = default;

namespace {

Result<TetMesh> make_mesh(const MeshSource& src, const std::string& bake_dir, Warnings& warnings) {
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
  if (!src.generated_box) return load_tet_mesh(src.path, warnings);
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

std::string bake_cache_path(const SceneDesc& scene, const BodyDesc& body) {
  const std::string stem = std::filesystem::path(scene.path).stem().string();
  return (std::filesystem::path(scene.bake_dir) / (stem + "." + body.name + ".qbake")).string();
}

Result<std::unique_ptr<World>> World::create(const SceneDesc& scene, Warnings& warnings,
                                             const CreateOptions& options) {
  std::unique_ptr<World> world(new World());
  Impl& w = *world->impl_;
  w.settings = scene.settings;
  w.scene = scene;
  w.clock = FixedStepClock(scene.settings.dt, scene.settings.max_substeps);
  w.registry.set_context<WorldSettings>(scene.settings);

  if (!scene.rigids.empty()) {
    auto rigid = RigidWorld::create(scene.rigids, scene.settings.gravity, warnings);
    if (!rigid.ok()) {
      Error err = rigid.error();
      if (err.file.empty()) err.file = scene.path;
      return err;
    }
    w.registry.set_context<RigidScenery>(RigidScenery{std::make_shared<RigidWorld>(std::move(rigid.value())), 0.0});
  }
  for (std::size_t bi = 0; bi < scene.bodies.size(); ++bi) {
    const BodyDesc& desc = scene.bodies[bi];
    const std::string body_key = "body." + desc.name;
    auto mesh = make_mesh(desc.mesh, scene.bake_dir, warnings);
    if (!mesh.ok()) {
      Error e = mesh.error();
      if (e.key.empty()) e.key = body_key + ".mesh";
      return e;
    }
    place_rest_shape(desc.initial, mesh.value());
    const TetMesh& m = mesh.value();
    const int n = m.vertex_count();

    Entity e = w.registry.create();
    w.registry.emplace<Body>(e, Body{desc.name, desc.method});
    FemModel& fem = w.registry.emplace<FemModel>(e);
    fem.assembly = make_fem_assembly(m, desc.material);
    fem.vertex_mass = compute_lumped_masses(m, desc.material.density);
    fem.total_mass = fem.vertex_mass.sum();
    fem.damping = desc.damping;

    std::vector<char> pinned(n, 0);
    for (std::size_t p = 0; p < desc.pins.size(); ++p) {
      int hits = 0;
      for (int k = 0; k < n; ++k) {
        const Vec3 x = m.rest_positions.col(k);
        if ((x.array() >= desc.pins[p].box_min.array()).all() &&
            (x.array() <= desc.pins[p].box_max.array()).all()) {
          pinned[k] = 1;
          ++hits;
        }
      }
      if (hits == 0)
        warnings.push_back(scene.path + ": '" + body_key + ".pins[" + std::to_string(p) +
                           "]': the pin box contains no vertex");
    }
    Pins& pins = w.registry.emplace<Pins>(e, make_pins(m.rest_positions, std::move(pinned)));
    // [[body.attachments]]: the attachment holding each free vertex (first box wins), or -1.
    std::vector<int> attached_to(n, -1);
    for (std::size_t a = 0; a < desc.attachments.size(); ++a) {
      const AttachmentDesc& ad = desc.attachments[a];
      int hits = 0;
      for (int v = 0; v < n; ++v) {
        const Vec3 x = m.rest_positions.col(v);
        if (pins.is_pinned[v] || attached_to[v] >= 0 || (x.array() < ad.box_min.array()).any() ||
            (x.array() > ad.box_max.array()).any())
          continue;
        attached_to[v] = static_cast<int>(a);
        ++hits;
      }
      if (hits == 0)
        warnings.push_back(scene.path + ": '" + body_key + ".attachments[" + std::to_string(a) +
                           "]': the box contains no free vertex");
    }

    Probes& probes = w.registry.emplace<Probes>(e);
    for (const auto& pd : desc.probes) {
      Probe pr{pd.name, pd.point, 0};
      (m.rest_positions.colwise() - pd.point).colwise().squaredNorm().minCoeff(&pr.vertex);
      probes.list.push_back(pr);
    }

    FullSpaceState& state = w.registry.emplace<FullSpaceState>(e);
    state.x = Eigen::Map<const VecX>(m.rest_positions.data(), 3 * n);
    state.v = VecX::Zero(3 * n);
    w.registry.emplace<StepForces>(e).external = VecX::Zero(3 * n);
    w.registry.emplace<UserForces>(e);
    if (desc.method == BodyMethod::Full) {
      FullSpaceWorkspace& ws = w.registry.emplace<FullSpaceWorkspace>(e);
      ws.solver = SparseCholesky(scene.settings.linear_solver);
      init_full_space_workspace(fem, pins, ws);
    }
    std::vector<Entity> domain_entities;
    std::shared_ptr<const PartitionData> partition;
    SubspaceBodyInputs springs;  // method springs: the split mesh and its springs
    if (desc.method == BodyMethod::Springs) {
      auto split = bake_spring_body(m, desc, fem, pins, warnings, springs);
      if (!split.ok()) {
        Error err = split.error();
        err.key = err.key.empty() ? body_key + ".domains" : body_key + "." + err.key;
        if (err.file.empty()) err.file = scene.path;
        return err;
      }
      for (int d = 0; d < springs.partition->domain_count(); ++d) {
        const Entity de = w.registry.create();
        w.registry.emplace<Domain>(de, Domain{e, d});
        w.registry.emplace<Basis>(de, Basis{split.value()[d].basis});
        w.registry.emplace<SandwichTerms>(de, SandwichTerms{split.value()[d].sandwich});
        domain_entities.push_back(de);
      }
      partition = springs.partition;
    } else if (desc.has_domains || desc.method != BodyMethod::Full) {
      BodyBakeSettings bs;
      bs.partition = desc.partition;
      if (!desc.has_domains) bs.partition.method = PartitionMethod::Single;
      bs.basis = desc.basis;
      if (!scene.bake_dir.empty())
        bs.cache_path = bake_cache_path(scene, desc);
      bs.force = options.force_bake;
      if (!desc.attachments.empty()) {
        bs.basis_fixed.assign(static_cast<std::size_t>(n), 0);
        for (int v = 0; v < n; ++v) bs.basis_fixed[static_cast<std::size_t>(v)] = attached_to[v] >= 0;
      }
      BakeProgress progress;
      if (options.bake_progress)
        progress = [&](const std::string& stage, double f) { options.bake_progress(desc.name, stage, f); };
      auto bake = bake_body(m, desc.material, fem.vertex_mass, pins.is_pinned, bs, warnings, progress);
      if (!bake.ok()) {
        Error err = bake.error();
        err.key = err.key.empty() ? body_key + ".domains" : body_key + "." + err.key;
        if (err.file.empty()) err.file = scene.path;
        return err;
      }
      if (!bake->from_cache && !bake->cache_note.empty()) warnings.push_back(bake->cache_note);
      w.registry.emplace<Partition>(e, Partition{bake->partition});
      w.registry.emplace<BakeReport>(e, BakeReport{bake->from_cache, bake->cache_note,
                                                   bake->partition_seconds, bake->basis_seconds});
      for (int d = 0; d < bake->partition->domain_count(); ++d) {
        const Entity de = w.registry.create();
        w.registry.emplace<Domain>(de, Domain{e, d});
        w.registry.emplace<Basis>(de, Basis{bake->domains[d].basis});
        w.registry.emplace<SandwichTerms>(de, SandwichTerms{bake->domains[d].sandwich});
        domain_entities.push_back(de);
      }
      partition = bake->partition;
      for (int i = 0; i < static_cast<int>(bake->partition->interfaces.size()); ++i)
        w.registry.emplace<Coupling>(w.registry.create(), Coupling{e, i});
    }
    {
      auto domain_of = [&](int v) {
        return partition->domain_of_vertex[springs.runtime_vertex.empty() ? v : springs.runtime_vertex[v]];
      };
      auto coupling_tet = [&](int t) {
        if (!partition || desc.method == BodyMethod::Springs) return false;
        const auto& tet = m.tets[static_cast<std::size_t>(t)];
        const int d0 = domain_of(tet[0]);
        return domain_of(tet[1]) != d0 || domain_of(tet[2]) != d0 || domain_of(tet[3]) != d0;
      };
      RenderSurface& surf = w.registry.emplace<RenderSurface>(e);
      if (!desc.render_surface.empty()) {
        // A detailed surface riding the tets: each of its vertices a fixed barycentric
        // combination of its containing (or nearest) tet's vertices.
        auto skin = load_surface_mesh(desc.render_surface, warnings);
        if (!skin.ok()) {
          Error err = skin.error();
          err.key = body_key + ".surface";
          return err;
        }
        SurfaceMesh& sm = skin.value();
        TetMesh placed_frame;  // the same placement as the tets
        placed_frame.rest_positions = std::move(sm.positions);
        place_rest_shape(desc.initial, placed_frame);
        auto emb = std::make_shared<SurfaceEmbedding>(embed_points(m, placed_frame.rest_positions));
        if (emb->outside > 0)
          warnings.push_back(desc.render_surface + ": " + std::to_string(emb->outside) + " of " +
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
      } else {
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
          for (int v : surf.vertices) surf.vertex_domain.push_back(domain_of(v));
          surf.coupling_triangle.assign(faces.size(), 0);
          for (std::size_t f = 0; f < faces.size(); ++f) surf.coupling_triangle[f] = coupling_tet(owner[f]);
        }
      }
    }
    if (!scene.rigids.empty()) {
      // Contact proxies: the free boundary vertices, grouped by domain for culling.
      ContactProxies& cp = w.registry.emplace<ContactProxies>(e);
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
      cp.by_domain.resize(partition ? static_cast<std::size_t>(partition->domain_count()) : 1);
      const RigidWorld& rigid_world = *w.registry.context<RigidScenery>().world;
      for (int v = 0; v < n; ++v) {
        if (attached_to[v] < 0) continue;
        const AttachmentDesc& ad = desc.attachments[static_cast<std::size_t>(attached_to[v])];
        const int r = rigid_world.find(ad.rigid);
        const RigidPose pose = rigid_world.pose(r);
        const double k = ad.stiffness > 0.0 ? ad.stiffness : 1000.0 * desc.material.youngs_modulus * cp.mean_edge;
        cp.attached.push_back({v, r, pose.orientation.inverse() * (Vec3(m.rest_positions.col(v)) - pose.position), k,
                               ad.damping_ratio});
      }
      for (int v = 0; v < n; ++v)
        if (on[v] && !pins.is_pinned[v] && attached_to[v] < 0 && desc.contact_enabled) {
          const int g = partition ? partition->domain_of_vertex[springs.runtime_vertex.empty() ? v : springs.runtime_vertex[v]] : 0;
          cp.by_domain[static_cast<std::size_t>(g)].push_back(static_cast<int>(cp.vertices.size()));
          cp.vertices.push_back(v);
        }
    }
    if (desc.method != BodyMethod::Full) {
      SubspaceBodyInputs in = std::move(springs);
      in.method = desc.method;
      if (desc.method != BodyMethod::Springs) {
        in.assembly = fem.assembly;
        in.partition = partition;
        in.vertex_mass = fem.vertex_mass;
      }
      in.domains = domain_entities;
      in.spring_stiffness = desc.spring_stiffness;
      std::vector<char> read(n, 0);
      for (const auto& p : probes.list) read[p.vertex] = 1;
      // Contact proxies and attached vertices: contact_detection reads them from FullSpaceState.
      if (const ContactProxies* cp = w.registry.try_get<ContactProxies>(e)) {
        for (int v : cp->vertices) read[v] = 1;
        for (const AttachedVertex& av : cp->attached) read[av.vertex] = 1;
      }
      if (scene.settings.reconstruct != ReconstructMode::Probes)
        for (int v : w.registry.get<RenderSurface>(e).vertices) read[v] = 1;
      for (int v = 0; v < n; ++v)
        if (read[v]) in.read_vertices.push_back(v);
      make_subspace_body(w.registry, e, in, scene.settings);
      // Cubature rules through their cache: keyed by the bases themselves and the settings.
      const bool wants_cubature = desc.cubature.domain != DomainCubature::Exact ||
                                  desc.cubature.interface != InterfaceCubature::Exact;
      std::string cub_path;
      std::uint64_t cub_key = 0;
      if (wants_cubature && !scene.bake_dir.empty()) {
        cub_path = std::filesystem::path(bake_cache_path(scene, desc)).replace_extension(".qcub").string();
        Hasher hk;
        hk.value(kCubatureFormatVersion).matrix(m.rest_positions).vector(m.tets).vector(pins.is_pinned);
        hk.value(static_cast<int>(desc.material.model)).value(desc.material.youngs_modulus);
        hk.value(desc.material.poisson_ratio).value(desc.material.density);
        hk.vector(partition->domain_of_vertex);
        for (Entity de : domain_entities) hk.matrix(w.registry.get<Basis>(de).data->U);
        const auto& c = desc.cubature;
        hk.value(static_cast<int>(c.domain)).value(static_cast<int>(c.interface)).value(c.samples);
        hk.value(c.tolerance).value(c.training_poses).value(c.seed);
        cub_key = hk.digest();
      }
      Result<CubatureData> cub = Error{"", 0, "", "not loaded"};
      if (!cub_path.empty() && !options.force_bake) {
        cub = load_cubature_cache(cub_path, cub_key);
        if (!cub.ok() && std::filesystem::exists(cub_path)) warnings.push_back(cub.error().to_string() + "; rebaking");
      }
      if (!cub.ok()) {
        std::function<void(const std::string&, double)> cub_progress;
        if (options.bake_progress)
          cub_progress = [&](const std::string& stage, double f) { options.bake_progress(desc.name, stage, f); };
        cub = bake_cubature(w.registry, e, desc.cubature, cub_progress);
        if (cub.ok() && !cub_path.empty()) {
          auto st = save_cubature_cache(cub_path, cub_key, cub.value());
          if (!st.ok()) warnings.push_back("cubature cache not written: " + st.error().to_string());
        }
      }
      if (!cub.ok()) {
        Error err = cub.error();
        err.key = body_key + ".cubature";
        if (err.file.empty()) err.file = scene.path;
        return err;
      }
      SubspaceModel& sm = w.registry.get<SubspaceModel>(e);
      sm.cubature = std::make_shared<const CubatureData>(std::move(cub.value()));
      // Non-uniform interface weights make A asymmetric: Cholesky no longer applies.
      if (desc.cubature.interface == InterfaceCubature::Nonuniform) sm.solver = ReducedSolver::Lu;
    }
    w.registry.emplace<TetMesh>(e, std::move(mesh.value()));

    w.bodies.push_back(e);
    w.names.push_back(desc.name);
  }

  build_pipeline(w.scheduler);
  auto valid = w.scheduler.validate(loader_components());
  if (!valid.ok()) return valid.error();

  // Initial rigid velocity v + ω × (x − c) about the centre of mass of the free vertices.
  for (std::size_t bi = 0; bi < scene.bodies.size(); ++bi) {
    const BodyInitial& init = scene.bodies[bi].initial;
    if (init.velocity == Vec3::Zero() && init.angular_velocity == Vec3::Zero()) continue;
    const Entity e = w.bodies[bi];
    const VecX& mass = w.registry.get<FemModel>(e).vertex_mass;
    const auto& pinned = w.registry.get<Pins>(e).is_pinned;
    const VecX x = w.registry.get<FullSpaceState>(e).x;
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
    world->set_state(static_cast<BodyId>(bi), x, v);
  }
  return world;
}

Result<std::unique_ptr<World>> World::load(const std::string& scene_path,
                                           const std::vector<std::string>& overrides,
                                           Warnings& warnings) {
  auto scene = load_scene(scene_path, overrides);
  if (!scene.ok()) return scene.error();
  return create(scene.value(), warnings);
}

StepStatus World::step() {
  Impl& w = *impl_;
  w.snapshot.resize(w.bodies.size());
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    auto& snap = w.snapshot[i];
    snap.full = w.registry.get<FullSpaceState>(w.bodies[i]);
    if (const SubspaceModel* m = w.subspace(static_cast<BodyId>(i))) {
      snap.frames.resize(m->domains.size());
      snap.reduced.resize(m->domains.size());
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        snap.frames[d] = w.registry.get<RigidFrame>(m->domains[d]);
        snap.reduced[d] = w.registry.get<ReducedState>(m->domains[d]);
      }
    }
  }

  StepContext ctx{w.settings.dt, w.stats.steps, w.time};
  StepStatus status = w.scheduler.run_step(w.registry, ctx);
  int newton = 0;
  for (Entity e : w.bodies) {
    if (const auto* ws = w.registry.try_get<FullSpaceWorkspace>(e)) newton += ws->newton_iterations;
    if (const auto* sys = w.registry.try_get<UnifiedSystem>(e)) newton += sys->newton_iterations;
  }
  w.stats.last_newton_iterations = newton;
  if (status.failed()) {
    // Roll back so the caller keeps the last valid state (and never sees NaNs).
    for (std::size_t i = 0; i < w.bodies.size(); ++i) {
      const auto& snap = w.snapshot[i];
      w.registry.get<FullSpaceState>(w.bodies[i]) = snap.full;
      if (const SubspaceModel* m = w.subspace(static_cast<BodyId>(i)))
        for (std::size_t d = 0; d < m->domains.size(); ++d) {
          w.registry.get<RigidFrame>(m->domains[d]) = snap.frames[d];
          w.registry.get<ReducedState>(m->domains[d]) = snap.reduced[d];
        }
    }
    ++w.stats.failed_steps;
    return status;
  }
  w.stats.newton_iterations += newton;
  if (status.has(StepFlag::ElementsClamped)) ++w.stats.clamped_steps;
  if (status.has(StepFlag::NewtonNotConverged)) ++w.stats.unconverged_steps;
  ++w.stats.steps;
  w.time += w.settings.dt;
  return status;
}

StepStatus World::advance(double frame_dt) {
  const auto tick = impl_->clock.advance(frame_dt);
  StepStatus all;
  for (int i = 0; i < tick.steps; ++i) {
    all.merge(step());
    if (all.failed()) break;
  }
  if (tick.dropped_time) all.set(StepFlag::MaxSubStepsReached);
  impl_->alpha = tick.alpha;
  return all;
}

double World::interpolation_alpha() const { return impl_->alpha; }
int World::body_count() const { return static_cast<int>(impl_->bodies.size()); }

BodyId World::find_body(const std::string& name) const {
  auto it = std::find(impl_->names.begin(), impl_->names.end(), name);
  return it == impl_->names.end() ? -1 : static_cast<BodyId>(it - impl_->names.begin());
}

const std::string& World::body_name(BodyId b) const { return impl_->names.at(b); }

int World::vertex_count(BodyId b) const {
  return impl_->registry.get<TetMesh>(impl_->bodies.at(b)).vertex_count();
}

namespace {

// Every vertex of a body in domains, reconstructed now (the step keeps only the read ones).
FullSpaceState reconstruct_all(Registry& registry, Entity e, const SubspaceModel& m) {
  FullSpaceState s = registry.get<FullSpaceState>(e);
  reconstruct_body(registry, m, nullptr, s);
  return s;
}

}  // namespace

Mat3X World::positions(BodyId b) const {
  const SubspaceModel* m = impl_->subspace(b);
  if (m && m->reconstruct != ReconstructMode::All) {
    const FullSpaceState s = reconstruct_all(impl_->registry, impl_->bodies[b], *m);
    return Eigen::Map<const Mat3X>(s.x.data(), 3, s.x.size() / 3);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies.at(b));
  return Eigen::Map<const Mat3X>(s.x.data(), 3, s.x.size() / 3);
}

Mat3X World::velocities(BodyId b) const {
  const SubspaceModel* m = impl_->subspace(b);
  if (m && m->reconstruct != ReconstructMode::All) {
    const FullSpaceState s = reconstruct_all(impl_->registry, impl_->bodies[b], *m);
    return Eigen::Map<const Mat3X>(s.v.data(), 3, s.v.size() / 3);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies.at(b));
  return Eigen::Map<const Mat3X>(s.v.data(), 3, s.v.size() / 3);
}

const RenderSurface& World::surface(BodyId b) const {
  return impl_->registry.get<RenderSurface>(impl_->bodies.at(b));
}

void World::surface_positions(BodyId b, Mat3X& out) const {
  const auto& surf = surface(b);
  const SubspaceModel* m = impl_->subspace(b);
  if (m && m->reconstruct == ReconstructMode::Probes) {
    auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[b]);
    reconstruct_body(impl_->registry, *m, &surf.vertices, s);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies.at(b));
  if (surf.embedding) {
    apply_embedding(*surf.embedding, impl_->registry.get<TetMesh>(impl_->bodies[b]), s.x, out);
    return;
  }
  out.resize(3, static_cast<Eigen::Index>(surf.vertices.size()));
  for (std::size_t i = 0; i < surf.vertices.size(); ++i) out.col(i) = s.x.segment<3>(3 * surf.vertices[i]);
}

bool World::apply_vertex_force(BodyId b, int vertex, const Vec3& force) {
  if (b < 0 || b >= body_count() || vertex < 0 || vertex >= vertex_count(b) || !force.allFinite())
    return false;
  impl_->registry.get<UserForces>(impl_->bodies[b]).pending.push_back({vertex, force});
  return true;
}

bool World::set_state(BodyId b, const VecX& x, const VecX& v) {
  if (b < 0 || b >= body_count()) return false;
  auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[b]);
  if (x.size() != s.x.size() || v.size() != s.v.size() || !x.allFinite() || !v.allFinite())
    return false;
  s.x = x;
  s.v = v;
  if (const SubspaceModel* m = impl_->subspace(b)) {
    project_state_to_domains(impl_->registry, impl_->bodies[b], x, v);
    reconstruct_body(impl_->registry, *m, nullptr, s);  // what the domains can represent
  }
  return true;
}

WorldState World::state() const {
  const Impl& w = *impl_;
  WorldState out;
  out.step = w.stats.steps;
  out.time = w.time;
  out.bodies.resize(w.bodies.size());
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    BodyStateRecord& rec = out.bodies[i];
    if (const SubspaceModel* m = w.subspace(static_cast<BodyId>(i))) {
      rec.domains.resize(m->domains.size());
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        const auto& f = w.registry.get<RigidFrame>(m->domains[d]);
        const auto& r = w.registry.get<ReducedState>(m->domains[d]);
        rec.domains[d] = {f.c, f.R, f.v, f.w, f.w_local_prev, r.q, r.qd};
      }
    } else {
      const auto& s = w.registry.get<FullSpaceState>(w.bodies[i]);
      rec.x = s.x;
      rec.v = s.v;
    }
  }
  if (const RigidScenery* rs = w.registry.try_context<RigidScenery>(); rs && rs->world)
    for (int i = 0; i < rs->world->body_count(); ++i) {
      const RigidPose p = rs->world->pose(i);
      out.rigids.push_back({p.position, p.orientation, p.velocity, p.angular_velocity});
    }
  return out;
}

Status World::restore(const WorldState& state) {
  Impl& w = *impl_;
  auto mismatch = [](const std::string& what) { return Error{"", 0, "", "state does not fit this world: " + what}; };
  if (state.bodies.size() != w.bodies.size())
    return mismatch(std::to_string(state.bodies.size()) + " bodies for " + std::to_string(w.bodies.size()));
  RigidScenery* scenery = w.registry.try_context<RigidScenery>();
  const std::size_t rigid_count = scenery && scenery->world ? static_cast<std::size_t>(scenery->world->body_count()) : 0;
  if (state.rigids.size() != rigid_count)
    return mismatch(std::to_string(state.rigids.size()) + " rigid bodies for " + std::to_string(rigid_count));
  for (const auto& r : state.rigids)
    if (!r.position.allFinite() || !r.orientation.coeffs().allFinite() || !r.velocity.allFinite() ||
        !r.angular_velocity.allFinite() || r.orientation.norm() == 0.0)
      return mismatch("a rigid body's state is not finite");
  // Validate everything first, so a bad state changes nothing.
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    const BodyStateRecord& rec = state.bodies[i];
    const std::string& name = w.names[i];
    if (const SubspaceModel* m = w.subspace(static_cast<BodyId>(i))) {
      if (rec.domains.size() != m->domains.size())
        return mismatch("body '" + name + "' has " + std::to_string(m->domains.size()) + " domains, the state " +
                        std::to_string(rec.domains.size()));
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        const auto& r = w.registry.get<ReducedState>(m->domains[d]);
        const auto& dr = rec.domains[d];
        if (dr.q.size() != r.q.size() || dr.qd.size() != r.qd.size())
          return mismatch("body '" + name + "' domain " + std::to_string(d) + " has " + std::to_string(r.q.size()) +
                          " modes, the state " + std::to_string(dr.q.size()));
        if (!dr.q.allFinite() || !dr.qd.allFinite() || !dr.c.allFinite() || !dr.R.allFinite() ||
            !dr.v.allFinite() || !dr.w.allFinite() || !dr.w_local_prev.allFinite())
          return mismatch("body '" + name + "' domain " + std::to_string(d) + " is not finite");
      }
    } else {
      const auto& s = w.registry.get<FullSpaceState>(w.bodies[i]);
      if (rec.x.size() != s.x.size() || rec.v.size() != s.v.size())
        return mismatch("body '" + name + "' has " + std::to_string(s.x.size() / 3) + " vertices, the state " +
                        std::to_string(rec.x.size() / 3));
      if (!rec.x.allFinite() || !rec.v.allFinite()) return mismatch("body '" + name + "' is not finite");
    }
  }
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    const BodyStateRecord& rec = state.bodies[i];
    auto& s = w.registry.get<FullSpaceState>(w.bodies[i]);
    if (const SubspaceModel* m = w.subspace(static_cast<BodyId>(i))) {
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        auto& f = w.registry.get<RigidFrame>(m->domains[d]);
        auto& r = w.registry.get<ReducedState>(m->domains[d]);
        const auto& dr = rec.domains[d];
        f.c = dr.c;
        f.R = dr.R;
        f.v = dr.v;
        f.w = dr.w;
        f.w_local_prev = dr.w_local_prev;
        r.q = dr.q;
        r.qd = dr.qd;
      }
      reconstruct_body(w.registry, *m, m->reconstruct == ReconstructMode::All ? nullptr : &m->read_vertices, s);
    } else {
      s.x = rec.x;
      s.v = rec.v;
    }
  }
  for (std::size_t i = 0; i < rigid_count; ++i) {
    const auto& r = state.rigids[i];
    scenery->world->set_pose(static_cast<int>(i), {r.position, r.orientation, r.velocity, r.angular_velocity});
  }
  w.stats.steps = state.step;
  w.time = state.time;
  return Ok{};
}

const SceneDesc& World::scene() const { return impl_->scene; }

namespace {
const RigidWorld* rigid_world(const Registry& registry) {
  const RigidScenery* rs = registry.try_context<RigidScenery>();
  return rs ? rs->world.get() : nullptr;
}
}  // namespace

int World::rigid_count() const {
  const RigidWorld* rw = rigid_world(impl_->registry);
  return rw ? rw->body_count() : 0;
}

int World::find_rigid(const std::string& name) const {
  const RigidWorld* rw = rigid_world(impl_->registry);
  return rw ? rw->find(name) : -1;
}

RigidStateRecord World::rigid_state(int rigid) const {
  const RigidPose p = rigid_world(impl_->registry)->pose(rigid);
  return {p.position, p.orientation, p.velocity, p.angular_velocity};
}

void World::rigid_surface(int rigid, Mat3X& positions, std::vector<std::array<int, 3>>& triangles,
                          double plane_extent, const Vec3& plane_centre) const {
  rigid_world(impl_->registry)->surface_triangles(rigid, positions, triangles, plane_extent, plane_centre);
}

int World::contact_count(BodyId b) const {
  return static_cast<int>(impl_->registry.get<StepForces>(impl_->bodies.at(b)).contacts.size());
}

std::vector<ProbeSample> World::probe_samples() const {
  std::vector<ProbeSample> out;
  for (std::size_t i = 0; i < impl_->bodies.size(); ++i) {
    const Entity e = impl_->bodies[i];
    const auto& s = impl_->registry.get<FullSpaceState>(e);
    for (const auto& p : impl_->registry.get<Probes>(e).list)
      out.push_back({impl_->names[i], p.name, s.x.segment<3>(3 * p.vertex)});
  }
  return out;
}

const WorldSettings& World::settings() const { return impl_->settings; }
double World::time() const { return impl_->time; }
const WorldStats& World::stats() const { return impl_->stats; }
std::string World::timing_table() const {
  return impl_->scheduler.format_table() + "\n" + impl_->scheduler.format_stage_table();
}
const Scheduler& World::scheduler() const { return impl_->scheduler; }
void World::reset_timings() { impl_->scheduler.reset_timings(); }
Registry& World::registry() { return impl_->registry; }
Entity World::entity(BodyId b) const { return impl_->bodies.at(b); }

}  // namespace quilt
