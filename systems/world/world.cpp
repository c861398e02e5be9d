// World: the registry and the scheduler of one scene; create() runs the body builders
// (body_builders.hpp), step() the pipeline (systems/pipeline.cpp).
#include "quilt/world.hpp"

#include <algorithm>
#include <filesystem>

#include "quilt/components/body.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/full_space_workspace.hpp"
#include "quilt/components/probe.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/contact/rigid_world.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/surface_embedding.hpp"
#include "quilt/engine/fixed_step_clock.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/schedule/scheduler.hpp"
#include "systems/pipeline.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/subspace_body.hpp"
#include "systems/world/body_builders.hpp"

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

  bool has(BodyId b) const { return b >= 0 && static_cast<std::size_t>(b) < bodies.size(); }
  const SubspaceModel* subspace(BodyId b) const { return registry.try_get<SubspaceModel>(bodies[b]); }
};

World::World() : impl_(std::make_unique<Impl>()) {}
World::~World() = default;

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
  if (auto st = build_rigid_scenery(scene, w.registry, warnings); !st.ok()) return st.error();

  using Builder = Status (*)(BodyBuild&);
  static constexpr Builder kBuilders[] = {
      build_tet_mesh,           build_fem_model,      build_pins_and_attachments,
      build_probes_and_state,   build_partition_and_bake, build_render_surface,
      build_contact_proxies,    build_subspace_model,
  };
  for (const BodyDesc& desc : scene.bodies) {
    BodyBuild b{scene, desc, options, warnings, w.registry};
    for (Builder build : kBuilders)
      if (auto st = build(b); !st.ok()) return st.error();
    w.registry.emplace<TetMesh>(b.entity, std::move(b.mesh));
    w.bodies.push_back(b.entity);
    w.names.push_back(desc.name);
  }

  build_pipeline(w.scheduler);
  auto valid = w.scheduler.validate(loader_components());
  if (!valid.ok()) return valid.error();
  for (std::size_t bi = 0; bi < scene.bodies.size(); ++bi)
    apply_initial_velocity(*world, static_cast<BodyId>(bi), scene.bodies[bi].initial);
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

bool World::has_body(BodyId b) const { return impl_->has(b); }

const std::string& World::body_name(BodyId b) const {
  static const std::string kNone;
  return impl_->has(b) ? impl_->names[b] : kNone;
}

int World::vertex_count(BodyId b) const {
  return impl_->has(b) ? impl_->registry.get<TetMesh>(impl_->bodies[b]).vertex_count() : 0;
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
  if (!impl_->has(b)) return Mat3X(3, 0);
  const SubspaceModel* m = impl_->subspace(b);
  if (m && m->reconstruct != ReconstructMode::All) {
    const FullSpaceState s = reconstruct_all(impl_->registry, impl_->bodies[b], *m);
    return Eigen::Map<const Mat3X>(s.x.data(), 3, s.x.size() / 3);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[b]);
  return Eigen::Map<const Mat3X>(s.x.data(), 3, s.x.size() / 3);
}

Mat3X World::velocities(BodyId b) const {
  if (!impl_->has(b)) return Mat3X(3, 0);
  const SubspaceModel* m = impl_->subspace(b);
  if (m && m->reconstruct != ReconstructMode::All) {
    const FullSpaceState s = reconstruct_all(impl_->registry, impl_->bodies[b], *m);
    return Eigen::Map<const Mat3X>(s.v.data(), 3, s.v.size() / 3);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[b]);
  return Eigen::Map<const Mat3X>(s.v.data(), 3, s.v.size() / 3);
}

const RenderSurface& World::surface(BodyId b) const {
  static const RenderSurface kNone;
  return impl_->has(b) ? impl_->registry.get<RenderSurface>(impl_->bodies[b]) : kNone;
}

void World::surface_positions(BodyId b, Mat3X& out) const {
  if (!impl_->has(b)) {
    out.resize(3, 0);
    return;
  }
  const auto& surf = surface(b);
  const SubspaceModel* m = impl_->subspace(b);
  if (m && m->reconstruct == ReconstructMode::Probes) {
    auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[b]);
    reconstruct_body(impl_->registry, *m, &surf.vertices, s);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[b]);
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

Result<RigidStateRecord> World::rigid_state(int rigid) const {
  if (rigid < 0 || rigid >= rigid_count())
    return Error{"", 0, "", "no rigid body " + std::to_string(rigid) + " (the world has " +
                                std::to_string(rigid_count()) + ")"};
  const RigidPose p = rigid_world(impl_->registry)->pose(rigid);
  return RigidStateRecord{p.position, p.orientation, p.velocity, p.angular_velocity};
}

void World::rigid_surface(int rigid, Mat3X& positions, std::vector<std::array<int, 3>>& triangles,
                          double plane_extent, const Vec3& plane_centre) const {
  if (rigid < 0 || rigid >= rigid_count()) {
    positions.resize(3, 0);
    triangles.clear();
    return;
  }
  rigid_world(impl_->registry)->surface_triangles(rigid, positions, triangles, plane_extent, plane_centre);
}

int World::contact_count(BodyId b) const {
  return impl_->has(b) ? static_cast<int>(impl_->registry.get<StepForces>(impl_->bodies[b]).contacts.size()) : 0;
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
Entity World::entity(BodyId b) const { return impl_->has(b) ? impl_->bodies[b] : Entity{}; }

}  // namespace quilt
