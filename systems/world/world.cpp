// World: the registry and the scheduler of one scene; create() runs the body builders
// (body_builders.hpp), step() the pipeline (systems/pipeline.cpp).
#include "quilt/world.hpp"

#include <btBulletDynamicsCommon.h>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "quilt/components/body.hpp"
#include "quilt/components/budget.hpp"
#include "quilt/components/detail_levels.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/partition.hpp"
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
#include "quilt/engine/util/step_team.hpp"
#include "systems/pipeline.hpp"
#include "systems/step/sleep.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/subspace_body.hpp"
#include "quilt/bullet.hpp"
#include "systems/world/body_builders.hpp"
#include "systems/world/body_cut.hpp"
#include "systems/world/budget_search.hpp"
#include "systems/world/detail_levels.hpp"
#include "systems/world/spin_substeps.hpp"

namespace quilt {
namespace {

/// Sets the OpenMP thread count of the calling thread for one step and puts it back after, so a
/// world's thread count does not leak into the game's own OpenMP code. 0: leave as it is.
class ThreadScope {
 public:
  explicit ThreadScope(int threads) : saved_(threads > 0 ? omp_get_max_threads() : 0) {
    if (threads > 0) omp_set_num_threads(threads);
  }
  ~ThreadScope() {
    if (saved_ > 0) omp_set_num_threads(saved_);
  }
  ThreadScope(const ThreadScope&) = delete;
  ThreadScope& operator=(const ThreadScope&) = delete;

 private:
  int saved_;
};

/// A state the user sets (set_state, restore) starts the stability check's whole-run energy
/// bound again from the energy it holds (taken at the next step's start).
void restart_energy_history(Registry& registry, Entity body) {
  if (UnifiedSystem* sys = registry.try_get<UnifiedSystem>(body)) {
    sys->reference_energy = -1.0;
    sys->work_done = 0.0;
  }
}

}  // namespace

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
  // A fast spin's substeps: each body's user forces, and the rigid poses to roll back to.
  std::vector<std::vector<VertexForce>> pending_copy;
  std::vector<RigidPose> rigid_copy;
  std::vector<DomainRef> spin_domains;  // spin_substeps' scratch
  double last_h = 1.0 / 60.0;  // the last pipeline run's step: dt, or dt / k in a fast spin's substeps

  // Body handles: BodyId = slot | generation << kSlotBits. The live bodies are `bodies`,
  // `names` and `ids` in creation order (the order of state(), probe_samples(), ...); a slot
  // maps a handle to its position there. Removing a body bumps its slot's generation, so every
  // copy of the old id stops naming anything, even after add_body reuses the slot.
  static constexpr int kSlotBits = 20;
  static constexpr int kSlotMask = (1 << kSlotBits) - 1;
  static constexpr int kGenerationMask = (1 << (31 - kSlotBits)) - 1;
  std::vector<BodyId> ids;
  struct Slot {
    int generation = 0;
    int position = -1;  ///< in `bodies`; -1 while free
  };
  std::vector<Slot> slots;
  std::vector<int> free_slots;

  /// Position of a live body in `bodies`, or -1 for an id that names none.
  int pos(BodyId b) const {
    if (b < 0) return -1;
    const int slot = b & kSlotMask;
    if (static_cast<std::size_t>(slot) >= slots.size() || slots[slot].generation != (b >> kSlotBits)) return -1;
    return slots[slot].position;
  }
  const SubspaceModel* subspace_at(std::size_t p) const { return registry.try_get<SubspaceModel>(bodies[p]); }
  /// The body's detail levels, or null (a bad id, or a body without levels).
  const DetailLevels* levels_of(BodyId b) const {
    const int p = pos(b);
    return p < 0 ? nullptr : registry.try_get<DetailLevels>(bodies[static_cast<std::size_t>(p)]);
  }
  BodyId add(Entity e, const std::string& name) {
    int slot;
    if (!free_slots.empty()) {
      slot = free_slots.back();
      free_slots.pop_back();
    } else {
      slot = static_cast<int>(slots.size());
      slots.push_back({});
    }
    slots[slot].position = static_cast<int>(bodies.size());
    const BodyId id = slot | (slots[slot].generation << kSlotBits);
    bodies.push_back(e);
    names.push_back(name);
    ids.push_back(id);
    return id;
  }

  // Forces held over several steps (World::apply_vertex_force with a duration).
  struct HeldForce {
    BodyId body;
    int vertex;
    Vec3 force;
    double remaining;  ///< s of simulated time
  };
  std::vector<HeldForce> held;
  int threads = 0;  ///< OpenMP threads inside a step; 0: the process default
  // Render read-back scratch, per body position, sized on first use (no allocation after).
  std::size_t next_event = 0;    ///< the first of scene.events not yet made
  std::vector<CutEvent> cut_log;
  std::optional<Vec3> detail_point;  ///< the detail levels' distance policy (set_detail_point)
  mutable std::vector<Mat3X> render_positions;
  mutable std::vector<Mat3X> render_normals;
  /// The body's surface positions in its read-back scratch, once the id and the caller's
  /// buffer (`floats` values) are checked.
  Result<const Mat3X*> read_back(const World& world, BodyId b, std::size_t floats, const char* what);
};

World::World() : impl_(std::make_unique<Impl>()) {}
World::~World() = default;


namespace {

/// build_body, for a body with [body.budget] from the description its budget resolves to
/// (the search's bases and rules handed over in memory), with its BudgetReport.
Result<Entity> build_body_within_budget(const SceneDesc& scene, const BodyDesc& desc_in, const CreateOptions& options,
                                        Warnings& warnings, Registry& registry) {
  BodyDesc desc = desc_in;
  if (const auto& lv = desc.budget.levels; !lv.empty()) {
    // A description made in code is checked as the scene parser checks one.
    const auto& dist = desc.budget.level_distances;
    bool ok = lv.size() >= 2 && lv.size() <= 8 && (desc.budget.error == 0.0 || desc.budget.error == lv.front()) &&
              (dist.empty() || dist.size() + 1 == lv.size());
    for (std::size_t k = 0; ok && k < lv.size(); ++k) ok = lv[k] > 0.0 && lv[k] < 0.5 && (k == 0 || lv[k] > lv[k - 1]);
    for (std::size_t k = 0; ok && k < dist.size(); ++k) ok = dist[k] > 0.0 && std::isfinite(dist[k]) && (k == 0 || dist[k] > dist[k - 1]);
    ok = ok && desc.budget.level_energy_share >= 0.0 && std::isfinite(desc.budget.level_energy_share);
    if (!ok)
      return Error{scene.path, 0, "body." + desc.name + ".budget.levels",
                   "2 to 8 errors in (0, 0.5), rising (finest first; error, if given, is the first), and one "
                   "rising positive distance fewer (or none)"};
    desc.budget.error = lv.front();
  }
  if (!desc.budget.given()) {
    BodyBuild b{scene, desc, options, warnings, registry};
    if (auto st = build_body(b); !st.ok()) return st.error();
    return b.entity;
  }
  CreateOptions o = options;
  std::shared_ptr<const BudgetReference> reference;  // one full-space reference for every level
  for (int attempt = 0; attempt < 2; ++attempt) {
    std::map<std::string, std::string> bakes;
    auto choice = resolve_budget(scene, desc, o, warnings, bakes, &reference);
    if (!choice.ok()) return choice.error();
    const BodyDesc resolved = apply_budget(desc, choice.value());
    CreateOptions with = o;
    for (auto& [name, bytes] : bakes) with.bakes.insert_or_assign(name, std::move(bytes));
    // A fresh search has just made every file the choice needs (in `bakes`): a forced bake
    // asked for that search, not for the choice's bases and rules to be made a second time
    // (armadillo_101k: its rules trained again, 13 s).
    if (!choice->from_cache) with.force_bake = false;
    BodyBuild b{scene, resolved, with, warnings, registry};
    const Status st = build_body(b);
    // A cached choice is untrusted: one the body cannot be built with, or that does not give it
    // the counts it names, is searched again.
    const SubspaceModel* m = st.ok() ? registry.try_get<SubspaceModel>(b.entity) : nullptr;
    const bool fits = m && m->modes == choice->modes;
    if (st.ok() && fits) {
      registry.emplace<BudgetReport>(b.entity, std::move(choice.value()));
      if (auto lv = add_detail_levels(scene, desc, o, warnings, registry, b.entity, &reference); !lv.ok()) {
        destroy_body_entities(registry, b.entity);
        return lv.error();
      }
      return b.entity;
    }
    if (st.ok()) destroy_body_entities(registry, b.entity);
    if (!choice->from_cache) return st.ok() ? Error{scene.path, 0, "body." + desc.name + ".budget", "the budget's choice does not fit the body"} : st.error();
    warnings.push_back(scene.path + ": " + choice->file + ": the cached budget choice does not fit the body (" +
                       (st.ok() ? "its mode counts differ" : st.error().to_string()) + "); searching again");
    o.force_bake = true;
  }
  return Error{scene.path, 0, "body." + desc.name + ".budget", "the budget's choice does not fit the body"};
}

}  // namespace

Result<std::unique_ptr<World>> World::create(const SceneDesc& scene, Warnings& warnings,
                                             const CreateOptions& options) {
  std::unique_ptr<World> world(new World());
  Impl& w = *world->impl_;
  w.settings = scene.settings;
  w.scene = scene;
  w.clock = FixedStepClock(scene.settings.dt, scene.settings.max_substeps);
  w.registry.set_context<WorldSettings>(scene.settings);
  if (auto st = build_rigid_scenery(scene, w.registry, warnings, options.rigid_scenery); !st.ok()) return st.error();

  for (const BodyDesc& desc : scene.bodies) {
    auto e = build_body_within_budget(scene, desc, options, warnings, w.registry);
    if (!e.ok()) return e.error();
    w.add(e.value(), desc.name);
  }

  build_pipeline(w.scheduler);
  auto valid = w.scheduler.validate(loader_components());
  if (!valid.ok()) return valid.error();
  for (std::size_t bi = 0; bi < scene.bodies.size(); ++bi)
    apply_initial_velocity(*world, w.ids[bi], scene.bodies[bi].initial);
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
  // Held forces join this step's user forces; the ones whose time is up leave afterwards.
  for (const Impl::HeldForce& f : w.held)
    if (const int p = w.pos(f.body); p >= 0) {
      w.registry.get<UserForces>(w.bodies[p]).pending.push_back({f.vertex, f.force});
      wake_body(w.registry, w.bodies[p]);
    }
  // Scene events due by this step's start (half a step early: times are sums of dt).
  while (w.next_event < w.scene.events.size() && w.scene.events[w.next_event].time <= w.time + 0.5 * w.settings.dt) {
    const SceneEvent& ev = w.scene.events[w.next_event++];
    const BodyId b = find_body(ev.body);
    const bool is_cut = ev.action == SceneEventAction::Cut;
    Status made = Ok{};
    if (b < 0) made = Error{"", 0, "", "no body named '" + ev.body + "'"};
    else if (is_cut) {
      if (auto r = cut(b, ev.point, ev.normal, ev.radius); !r.ok()) made = r.error();
    } else if (auto r = set_level(b, ev.level); !r.ok()) {
      made = r.error();  // a coarser level that waits is not a refusal
    }
    if (!made.ok()) {
      StepStatus refused;
      refused.set(StepFlag::EventRefused);
      char when[64];
      std::snprintf(when, sizeof when, "%.6g", ev.time);
      refused.message = w.scene.path + ": [[events]] " + (is_cut ? "cut" : "level") + " of '" + ev.body + "' at t = " + when +
                        " s: " + made.error().to_string();
      return refused;
    }
  }
  // Waiting coarser levels, and the distance policy.
  {
    const LevelUpdate lu = update_detail_levels(w.registry, w.bodies, w.detail_point, w.settings.gravity);
    w.stats.level_switches += lu.switched;
    w.stats.deferred_level_steps += lu.deferred;
  }
  const ThreadScope threads(w.threads);
  w.snapshot.resize(w.bodies.size());
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    auto& snap = w.snapshot[i];
    snap.full = w.registry.get<FullSpaceState>(w.bodies[i]);
    if (const SubspaceModel* m = w.subspace_at(i)) {
      snap.frames.resize(m->domains.size());
      snap.reduced.resize(m->domains.size());
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        snap.frames[d] = w.registry.get<RigidFrame>(m->domains[d]);
        snap.reduced[d] = w.registry.get<ReducedState>(m->domains[d]);
      }
    }
  }

  // A world the game steps itself: its bodies' orientations as quilt's own step leaves them.
  RigidWorld* rigid = nullptr;
  if (RigidScenery* rs = w.registry.try_context<RigidScenery>(); rs && rs->world) rigid = rs->world.get();
  if (rigid) rigid->canonicalize_orientations();
  // A fast spin takes substeps (systems/world/spin_substeps.hpp); each sees the step's user
  // forces again, and a failed one rolls the rigid bodies back too (RigidDynamics has stepped
  // them in the substeps before it).
  const int substeps = spin_substeps(w.registry, w.bodies, w.settings.dt, w.settings.max_turn, w.spin_domains);
  if (substeps > 1) {
    w.pending_copy.resize(w.bodies.size());
    for (std::size_t i = 0; i < w.bodies.size(); ++i) w.pending_copy[i] = w.registry.get<UserForces>(w.bodies[i]).pending;
    w.rigid_copy.clear();
    if (rigid)
      for (int i = 0; i < rigid->body_count(); ++i) w.rigid_copy.push_back(rigid->alive(i) ? rigid->pose(i) : RigidPose{});
  }
  w.last_h = w.settings.dt / substeps;
  StepStatus status;
  auto run_substeps = [&] {
    for (int k = 0; k < substeps && !status.failed(); ++k) {
      if (k > 0)
        for (std::size_t i = 0; i < w.bodies.size(); ++i) w.registry.get<UserForces>(w.bodies[i]).pending = w.pending_copy[i];
      StepContext ctx{w.last_h, w.stats.steps, w.time + k * w.last_h};
      status = w.scheduler.run_step(w.registry, ctx);
    }
  };
  // One parallel region for the step's stages (engine/util/step_team.hpp) where every body is
  // solved by the block Cholesky. CHOLMOD and Eigen's dense LU and products parallelise in
  // regions of their own, which cannot open inside the team's: with them the team did not gain
  // (octopus_cut, its full-space arm domain under the Schur solver: 6.79–6.81 ms/step against
  // 6.68–6.70 in one pair, both 6.43–6.81 in another) where it does on the subspace bodies
  // (octopus 17 × 20: 1.90–1.94 against 2.02–2.03 ms, its first version alone).
  bool team = true;
  for (Entity e : w.bodies) {
    const auto* model = w.registry.try_get<SubspaceModel>(e);
    team = team && model && model->solver == ReducedSolver::Block && !w.registry.try_get<FullSpaceWorkspace>(e);
  }
  if (team) StepTeam::run(run_substeps);
  else run_substeps();
  if (substeps > 1 && status.failed() && rigid)
    for (int i = 0; i < static_cast<int>(w.rigid_copy.size()); ++i)
      if (rigid->alive(i)) rigid->set_pose(i, w.rigid_copy[static_cast<std::size_t>(i)]);
  if (!status.failed()) w.stats.spin_substeps += substeps - 1;
  for (Impl::HeldForce& f : w.held) f.remaining -= w.settings.dt;
  std::erase_if(w.held, [&](const Impl::HeldForce& f) { return f.remaining <= 0.5 * w.settings.dt || w.pos(f.body) < 0; });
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
      if (const SubspaceModel* m = w.subspace_at(i))
        for (std::size_t d = 0; d < m->domains.size(); ++d) {
          w.registry.get<RigidFrame>(m->domains[d]) = snap.frames[d];
          w.registry.get<ReducedState>(m->domains[d]) = snap.reduced[d];
        }
    }
    ++w.stats.failed_steps;
    return status;
  }
  w.stats.newton_iterations += newton;
  w.stats.sleeping_bodies = 0;
  for (Entity e : w.bodies)
    if (w.registry.has<Asleep>(e)) ++w.stats.sleeping_bodies;
  if (status.has(StepFlag::ElementsClamped)) ++w.stats.clamped_steps;
  if (status.has(StepFlag::NewtonNotConverged)) ++w.stats.unconverged_steps;
  if (status.has(StepFlag::ContactCapacityExceeded)) ++w.stats.contact_overflow_steps;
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
  return it == impl_->names.end() ? -1 : impl_->ids[static_cast<std::size_t>(it - impl_->names.begin())];
}

std::vector<BodyId> World::body_ids() const { return impl_->ids; }

bool World::has_body(BodyId b) const { return impl_->pos(b) >= 0; }

const std::string& World::body_name(BodyId b) const {
  static const std::string kNone;
  const int p = impl_->pos(b);
  return p >= 0 ? impl_->names[p] : kNone;
}

int World::vertex_count(BodyId b) const {
  const int p = impl_->pos(b);
  return p >= 0 ? impl_->registry.get<TetMesh>(impl_->bodies[p]).vertex_count() : 0;
}

namespace {

// Every vertex of a body in domains, reconstructed now (the step keeps only the read ones).
FullSpaceState reconstruct_all(Registry& registry, Entity e, const SubspaceModel& m) {
  FullSpaceState s = registry.get<FullSpaceState>(e);
  reconstruct_body(registry, m, nullptr, s);
  return s;
}

}  // namespace

namespace {

/// x or v (`field`) of every vertex as 3 × n, reconstructed when the step keeps only some.
Mat3X vertex_field(Registry& registry, Entity e, const SubspaceModel* m, VecX FullSpaceState::*field) {
  if (m && m->reconstruct != ReconstructMode::All) {
    const FullSpaceState s = reconstruct_all(registry, e, *m);
    return Eigen::Map<const Mat3X>((s.*field).data(), 3, (s.*field).size() / 3);
  }
  const VecX& f = registry.get<FullSpaceState>(e).*field;
  return Eigen::Map<const Mat3X>(f.data(), 3, f.size() / 3);
}

}  // namespace

Mat3X World::positions(BodyId b) const {
  const int p = impl_->pos(b);
  if (p < 0) return Mat3X(3, 0);
  return vertex_field(impl_->registry, impl_->bodies[p], impl_->subspace_at(p), &FullSpaceState::x);
}

Mat3X World::velocities(BodyId b) const {
  const int p = impl_->pos(b);
  if (p < 0) return Mat3X(3, 0);
  return vertex_field(impl_->registry, impl_->bodies[p], impl_->subspace_at(p), &FullSpaceState::v);
}

const RenderSurface& World::surface(BodyId b) const {
  static const RenderSurface kNone;
  const int p = impl_->pos(b);
  return p >= 0 ? impl_->registry.get<RenderSurface>(impl_->bodies[p]) : kNone;
}

void World::surface_positions(BodyId b, Mat3X& out) const {
  const int p = impl_->pos(b);
  if (p < 0) {
    out.resize(3, 0);
    return;
  }
  const auto& surf = surface(b);
  const SubspaceModel* m = impl_->subspace_at(p);
  if (m && m->reconstruct == ReconstructMode::Probes) {
    auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[p]);
    reconstruct_body(impl_->registry, *m, &surf.vertices, s);
  }
  const auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[p]);
  if (surf.embedding) {
    apply_embedding(*surf.embedding, impl_->registry.get<TetMesh>(impl_->bodies[p]), s.x, out);
    return;
  }
  out.resize(3, static_cast<Eigen::Index>(surf.vertices.size()));
  for (std::size_t i = 0; i < surf.vertices.size(); ++i) out.col(i) = s.x.segment<3>(3 * surf.vertices[i]);
}

namespace {

Error bad_body(BodyId b) { return Error{"", 0, "", "no body with id " + std::to_string(b)}; }

}  // namespace

Status World::apply_vertex_force(BodyId b, int vertex, const Vec3& force, double duration) {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  if (vertex < 0 || vertex >= vertex_count(b))
    return Error{"", 0, "", "body '" + impl_->names[p] + "' has no vertex " + std::to_string(vertex)};
  if (!force.allFinite()) return Error{"", 0, "", "the force is not finite"};
  if (!(duration >= 0.0) || !std::isfinite(duration)) return Error{"", 0, "", "the duration must be finite and >= 0"};
  wake_body(impl_->registry, impl_->bodies[p]);
  if (duration > 0.0)
    impl_->held.push_back({b, vertex, force, duration});
  else
    impl_->registry.get<UserForces>(impl_->bodies[p]).pending.push_back({vertex, force});
  return Ok{};
}

Status World::apply_vertex_impulse(BodyId b, int vertex, const Vec3& impulse) {
  if (!impulse.allFinite()) return Error{"", 0, "", "the impulse is not finite"};
  return apply_vertex_force(b, vertex, impulse / impl_->settings.dt);
}

void World::clear_forces(BodyId b) {
  const int p = impl_->pos(b);
  if (p < 0) return;
  std::erase_if(impl_->held, [&](const Impl::HeldForce& f) { return f.body == b; });
  impl_->registry.get<UserForces>(impl_->bodies[p]).pending.clear();
}

Status World::wake(BodyId b) {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  wake_body(impl_->registry, impl_->bodies[p]);
  return Ok{};
}

Status World::sleep(BodyId b) {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  sleep_body(impl_->registry, impl_->bodies[p]);
  return Ok{};
}

bool World::asleep(BodyId b) const {
  const int p = impl_->pos(b);
  if (p < 0) return false;
  return impl_->registry.has<Asleep>(impl_->bodies[p]);
}

Status World::set_state(BodyId b, const VecX& x, const VecX& v) {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  auto& s = impl_->registry.get<FullSpaceState>(impl_->bodies[p]);
  if (x.size() != s.x.size() || v.size() != s.v.size())
    return Error{"", 0, "", "set_state: body '" + impl_->names[p] + "' needs " + std::to_string(s.x.size()) +
                                " positions and velocities"};
  if (!x.allFinite() || !v.allFinite()) return Error{"", 0, "", "set_state: the state is not finite"};
  wake_body(impl_->registry, impl_->bodies[p]);
  s.x = x;
  s.v = v;
  if (const SubspaceModel* m = impl_->subspace_at(p)) {
    project_state_to_domains(impl_->registry, impl_->bodies[p], x, v);
    reconstruct_body(impl_->registry, *m, nullptr, s);  // what the domains can represent
    restart_energy_history(impl_->registry, impl_->bodies[p]);
  }
  return Ok{};
}

Result<CutResult> World::cut(BodyId b, const Vec3& point, const Vec3& normal, double radius) {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  auto r = cut_body(impl_->registry, impl_->bodies[p], point, normal, radius);
  if (!r.ok()) {
    Error e = r.error();
    e.message = "cut: body '" + impl_->names[p] + "': " + e.message;
    return e;
  }
  if (r->separated_faces > 0) {
    wake_body(impl_->registry, impl_->bodies[p]);
    impl_->cut_log.push_back({impl_->stats.steps, impl_->time, b, point, normal, radius, r.value()});
  }
  return r;
}

const std::vector<CutEvent>& World::cut_log() const { return impl_->cut_log; }

Result<bool> World::set_level(BodyId b, int level) {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  const int before = this->level(b);
  auto r = request_detail_level(impl_->registry, impl_->bodies[p], level, impl_->settings.gravity, false);
  if (!r.ok()) {
    Error e = r.error();
    e.message = "set_level: body '" + impl_->names[p] + "': " + e.message;
    return e;
  }
  if (r.value() && level != before) ++impl_->stats.level_switches;
  return r;
}

int World::level(BodyId b) const {
  const DetailLevels* dl = impl_->levels_of(b);
  return dl ? dl->current : 0;
}

int World::level_count(BodyId b) const {
  const DetailLevels* dl = impl_->levels_of(b);
  return dl ? static_cast<int>(dl->levels.size()) : 0;
}

int World::requested_level(BodyId b) const {
  const DetailLevels* dl = impl_->levels_of(b);
  return dl ? dl->requested : -1;
}

Result<LevelInfo> World::level_info(BodyId b, int level) const {
  const int p = impl_->pos(b);
  if (p < 0) return bad_body(b);
  const DetailLevels* dl = impl_->levels_of(b);
  if (!dl) return Error{"", 0, "", "level_info: body '" + impl_->names[p] + "' has no detail levels"};
  if (level < 0 || level >= static_cast<int>(dl->levels.size()))
    return Error{"", 0, "", "level_info: body '" + impl_->names[p] + "' has no level " + std::to_string(level)};
  const BudgetReport& c = dl->levels[static_cast<std::size_t>(level)].choice;
  return LevelInfo{c.target, c.modes, c.newton_iterations, c.cubature, c.cubature_tolerance, c.predicted_error, c.predicted_ms};
}

void World::set_detail_point(const Vec3& point) { impl_->detail_point = point; }
void World::clear_detail_point() { impl_->detail_point.reset(); }

WorldState World::state() const {
  const Impl& w = *impl_;
  WorldState out;
  out.step = w.stats.steps;
  out.time = w.time;
  out.bodies.resize(w.bodies.size());
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    BodyStateRecord& rec = out.bodies[i];
    if (const SubspaceModel* m = w.subspace_at(i)) {
      rec.domains.resize(m->domains.size());
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        const auto& f = w.registry.get<RigidFrame>(m->domains[d]);
        const auto& r = w.registry.get<ReducedState>(m->domains[d]);
        rec.domains[d] = {f.c, f.R, f.v, f.w, f.w_local_prev, r.q, r.qd};
      }
      if (const DetailLevels* dl = w.registry.try_get<DetailLevels>(w.bodies[i])) rec.level = dl->current;
    } else {
      const auto& s = w.registry.get<FullSpaceState>(w.bodies[i]);
      rec.x = s.x;
      rec.v = s.v;
    }
    if (const SleepState* sl = w.registry.try_get<SleepState>(w.bodies[i])) {
      rec.asleep = w.registry.has<Asleep>(w.bodies[i]);
      rec.quiet_time = sl->quiet_time;
      rec.island = sl->island;
      rec.sleep_lo = sl->lo;
      rec.sleep_hi = sl->hi;
    }
  }
  if (const RigidScenery* rs = w.registry.try_context<RigidScenery>(); rs && rs->world)
    for (int i = 0; i < rs->world->body_count(); ++i) {
      const RigidPose p = rs->world->alive(i) ? rs->world->pose(i) : RigidPose{};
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
    if (const SubspaceModel* m = w.subspace_at(i)) {
      if (rec.domains.size() != m->domains.size())
        return mismatch("body '" + name + "' has " + std::to_string(m->domains.size()) + " domains, the state " +
                        std::to_string(rec.domains.size()));
      // A state names its detail level; the domains' mode counts are that level's.
      const DetailLevels* dl = w.registry.try_get<DetailLevels>(w.bodies[i]);
      const int levels = dl ? static_cast<int>(dl->levels.size()) : 1;
      if (rec.level < 0 || rec.level >= levels)
        return mismatch("body '" + name + "' has no detail level " + std::to_string(rec.level));
      for (std::size_t d = 0; d < m->domains.size(); ++d) {
        const auto& dr = rec.domains[d];
        const Eigen::Index r = dl ? dl->levels[static_cast<std::size_t>(rec.level)].choice.modes[d]
                                  : w.registry.get<ReducedState>(m->domains[d]).q.size();
        if (dr.q.size() != r || dr.qd.size() != r)
          return mismatch("body '" + name + "' domain " + std::to_string(d) + " has " + std::to_string(r) +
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
    if (!std::isfinite(rec.quiet_time) || rec.quiet_time < 0.0 || !rec.sleep_lo.allFinite() || !rec.sleep_hi.allFinite())
      return mismatch("body '" + name + "': its sleep state is not finite");
    for (std::size_t k = 0; k < rec.island.size(); ++k) {
      const int r = rec.island[k];
      if (r < 0 || static_cast<std::size_t>(r) >= rigid_count)
        return mismatch("body '" + name + "' sleeps with rigid body " + std::to_string(r) + ", which this world lacks");
      if (k > 0 && r <= rec.island[k - 1]) return mismatch("body '" + name + "': its island is not in ascending order");
    }
  }
  // Everyone awake first (their islands too); the state's sleepers fall asleep again below.
  for (Entity e : w.bodies) wake_body(w.registry, e);
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    const BodyStateRecord& rec = state.bodies[i];
    auto& s = w.registry.get<FullSpaceState>(w.bodies[i]);
    if (DetailLevels* dl = w.registry.try_get<DetailLevels>(w.bodies[i])) {
      if (dl->current != rec.level)
        (void)request_detail_level(w.registry, w.bodies[i], rec.level, w.settings.gravity, true);  // checked above
      dl->requested = -1;
    }
    if (const SubspaceModel* m = w.subspace_at(i)) {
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
      restart_energy_history(w.registry, w.bodies[i]);
    } else {
      s.x = rec.x;
      s.v = rec.v;
    }
  }
  for (std::size_t i = 0; i < rigid_count; ++i) {
    const auto& r = state.rigids[i];
    if (!scenery->world->alive(static_cast<int>(i))) continue;
    scenery->world->set_pose(static_cast<int>(i), {r.position, r.orientation, r.velocity, r.angular_velocity});
  }
  for (std::size_t i = 0; i < w.bodies.size(); ++i) {
    const BodyStateRecord& rec = state.bodies[i];
    SleepState* sl = w.registry.try_get<SleepState>(w.bodies[i]);
    if (!sl) continue;
    sl->quiet_time = rec.quiet_time;
    if (!rec.asleep) continue;
    restore_sleep(w.registry, w.bodies[i], rec.island, rec.sleep_lo, rec.sleep_hi);
  }
  w.stats.steps = state.step;
  w.time = state.time;
  // Events at or after the restored time are due again (a cut at t happens at the start of the
  // step from t; a state recorded after that step is past it).
  w.next_event = 0;
  while (w.next_event < w.scene.events.size() && w.scene.events[w.next_event].time <= w.time - 0.5 * w.settings.dt)
    ++w.next_event;
  return Ok{};
}

const SceneDesc& World::scene() const { return impl_->scene; }

BakeFiles World::bake_files(BodyId b) const {
  const Entity e = entity(b);
  const BakeReport* report = e == Entity{} ? nullptr : impl_->registry.try_get<BakeReport>(e);
  if (!report) return {};
  BakeFiles files{report->bases_file, report->cubature_file, {}, report->directory, {}};
  if (const BudgetReport* budget = impl_->registry.try_get<BudgetReport>(e)) files.budget = budget->file;
  if (const DetailLevels* dl = impl_->registry.try_get<DetailLevels>(e))
    for (std::size_t k = 1; k < dl->levels.size(); ++k)
      files.levels.push_back({dl->levels[k].choice.file, dl->levels[k].bases_file, dl->levels[k].cubature_file});
  return files;
}

namespace {
const RigidWorld* rigid_world(const Registry& registry) {
  const RigidScenery* rs = registry.try_context<RigidScenery>();
  return rs ? rs->world.get() : nullptr;
}
// The slot a rigid handle names, −1 when it names nothing (stale, out of range, no scenery).
int rigid_slot(const Registry& registry, RigidId rigid) {
  const RigidWorld* rw = rigid_world(registry);
  return rw ? rw->slot(rigid) : -1;
}
}  // namespace

int World::rigid_count() const {
  const RigidWorld* rw = rigid_world(impl_->registry);
  return rw ? rw->live_count() : 0;
}

std::vector<RigidId> World::rigid_ids() const {
  std::vector<RigidId> out;
  if (const RigidWorld* rw = rigid_world(impl_->registry))
    for (int s = 0; s < rw->body_count(); ++s)
      if (rw->alive(s)) out.push_back(rw->handle(s));
  return out;
}

RigidId World::find_rigid(const std::string& name) const {
  const RigidWorld* rw = rigid_world(impl_->registry);
  return rw ? rw->handle(rw->find(name)) : -1;
}

const RigidDesc* World::rigid_desc(RigidId rigid) const {
  const int s = rigid_slot(impl_->registry, rigid);
  return s >= 0 ? &rigid_world(impl_->registry)->desc(s) : nullptr;
}

Result<RigidStateRecord> World::rigid_state(RigidId rigid) const {
  const int s = rigid_slot(impl_->registry, rigid);
  if (s < 0)
    return Error{"", 0, "", "no rigid body " + std::to_string(rigid) + " (the world has " +
                                std::to_string(rigid_count()) + ")"};
  const RigidPose p = rigid_world(impl_->registry)->pose(s);
  return RigidStateRecord{p.position, p.orientation, p.velocity, p.angular_velocity};
}

void World::rigid_surface(RigidId rigid, Mat3X& positions, std::vector<std::array<int, 3>>& triangles,
                          double plane_extent, const Vec3& plane_centre) const {
  const int s = rigid_slot(impl_->registry, rigid);
  if (s < 0) {
    positions.resize(3, 0);
    triangles.clear();
    return;
  }
  rigid_world(impl_->registry)->surface_triangles(s, positions, triangles, plane_extent, plane_centre);
}

double World::mass(BodyId b) const {
  const int p = impl_->pos(b);
  return p >= 0 ? impl_->registry.get<FemModel>(impl_->bodies[p]).total_mass : 0.0;
}

Vec3 World::linear_momentum(BodyId b) const {
  const int p = impl_->pos(b);
  if (p < 0) return Vec3::Zero();
  const VecX& m = impl_->registry.get<FemModel>(impl_->bodies[p]).vertex_mass;
  const Mat3X v = velocities(b);
  Vec3 sum = Vec3::Zero();
  for (Eigen::Index i = 0; i < v.cols() && i < m.size(); ++i) sum += m[i] * v.col(i);
  return sum;
}

bool World::has_rigid(RigidId rigid) const { return rigid_slot(impl_->registry, rigid) >= 0; }

Result<RigidId> World::add_rigid(const RigidDesc& desc, Warnings& warnings) {
  RigidScenery* rs = impl_->registry.try_context<RigidScenery>();
  if (!rs || !rs->world)
    return Error{"", 0, "", "this world has no rigid scenery: create it with a [[rigid]] entry or "
                            "CreateOptions::rigid_scenery = true"};
  auto added = rs->world->add(desc, warnings);
  if (!added.ok()) return added.error();
  wake_bodies_at_rigid(impl_->registry, added.value());
  return rs->world->handle(added.value());
}

Status World::remove_rigid(RigidId rigid) {
  const int s = rigid_slot(impl_->registry, rigid);
  if (s < 0) return Error{"", 0, "", "no rigid body " + std::to_string(rigid)};
  for (std::size_t p = 0; p < impl_->bodies.size(); ++p)
    if (const ContactProxies* cp = impl_->registry.try_get<ContactProxies>(impl_->bodies[p]))
      for (const AttachedVertex& av : cp->attached)
        if (av.rigid == s)
          return Error{"", 0, "", "body '" + impl_->names[p] + "' is attached to rigid body " + std::to_string(rigid) +
                                      "; remove the body first"};
  wake_bodies_at_rigid(impl_->registry, s);  // what rested on it, or slept with it, falls
  // The last step's contacts with it go too: its slot may name another body after the next add.
  for (Entity e : impl_->bodies) {
    auto& contacts = impl_->registry.get<StepForces>(e).contacts;
    contacts.erase(std::remove_if(contacts.begin(), contacts.end(), [&](const VertexContact& c) { return c.rigid == s; }),
                   contacts.end());
  }
  return impl_->registry.context<RigidScenery>().world->remove(s);
}

Status World::move_kinematic(RigidId rigid, const Vec3& velocity, const Vec3& angular_velocity) {
  const int slot = rigid_slot(impl_->registry, rigid);
  if (slot < 0) return Error{"", 0, "", "no rigid body " + std::to_string(rigid)};
  if (auto st = impl_->registry.context<RigidScenery>().world->set_kinematic_motion(slot, velocity, angular_velocity); !st.ok())
    return st;
  wake_bodies_at_rigid(impl_->registry, slot);
  return Ok{};
}

Status World::set_rigid_state(RigidId rigid, const RigidStateRecord& s) {
  const int slot = rigid_slot(impl_->registry, rigid);
  if (slot < 0) return Error{"", 0, "", "no rigid body " + std::to_string(rigid)};
  if (!s.position.allFinite() || !s.orientation.coeffs().allFinite() || !(s.orientation.norm() > 0.0) ||
      !s.velocity.allFinite() || !s.angular_velocity.allFinite())
    return Error{"", 0, "", "set_rigid_state: the state is not finite"};
  wake_bodies_at_rigid(impl_->registry, slot);  // where it was
  impl_->registry.context<RigidScenery>().world->set_pose(slot, {s.position, s.orientation, s.velocity, s.angular_velocity});
  wake_bodies_at_rigid(impl_->registry, slot);  // and where it is now
  return Ok{};
}

int World::contact_count(BodyId b) const {
  const int p = impl_->pos(b);
  return p >= 0 ? static_cast<int>(impl_->registry.get<StepForces>(impl_->bodies[p]).contacts.size()) : 0;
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
Entity World::entity(BodyId b) const {
  const int p = impl_->pos(b);
  return p >= 0 ? impl_->bodies[p] : Entity{};
}

// --- editing between steps ------------------------------------------------------------------

Result<BodyId> World::add_body(const BodyDesc& desc, Warnings& warnings) {
  Impl& w = *impl_;
  if (desc.name.empty()) return Error{"", 0, "body.name", "a body needs a name"};
  if (find_body(desc.name) >= 0) return Error{"", 0, "body." + desc.name, "a body of that name exists already"};
  if (!(desc.material.youngs_modulus > 0.0) || !std::isfinite(desc.material.youngs_modulus) ||
      !(desc.material.density > 0.0) || !std::isfinite(desc.material.density) ||
      !(desc.material.poisson_ratio > -1.0 && desc.material.poisson_ratio < 0.5))
    return Error{"", 0, "body." + desc.name + ".material",
                 "youngs_modulus and density must be finite and > 0, poisson_ratio in (-1, 0.5)"};
  for (const AttachmentDesc& a : desc.attachments)
    if (find_rigid(a.rigid) < 0)
      return Error{"", 0, "body." + desc.name + ".attachments", "no rigid body '" + a.rigid + "'"};
  // A failure part-way destroys what the builders made, so the world is as it was.
  const CreateOptions options;
  auto e = build_body_within_budget(w.scene, desc, options, warnings, w.registry);
  if (!e.ok()) return e.error();
  const BodyId id = w.add(e.value(), desc.name);
  apply_initial_velocity(*this, id, desc.initial);
  return id;
}

Status World::remove_body(BodyId b) {
  Impl& w = *impl_;
  const int p = w.pos(b);
  if (p < 0) return bad_body(b);
  wake_body(w.registry, w.bodies[p]);  // the rigid bodies resting on it fall
  destroy_body_entities(w.registry, w.bodies[p]);
  const std::size_t up = static_cast<std::size_t>(p);
  w.bodies.erase(w.bodies.begin() + p);
  w.names.erase(w.names.begin() + p);
  w.ids.erase(w.ids.begin() + p);
  if (up < w.snapshot.size()) w.snapshot.erase(w.snapshot.begin() + p);
  if (up < w.render_positions.size()) w.render_positions.erase(w.render_positions.begin() + p);
  if (up < w.render_normals.size()) w.render_normals.erase(w.render_normals.begin() + p);
  const int slot = b & Impl::kSlotMask;
  w.slots[slot].position = -1;
  w.slots[slot].generation = (w.slots[slot].generation + 1) & Impl::kGenerationMask;
  w.free_slots.push_back(slot);
  for (std::size_t i = up; i < w.ids.size(); ++i) w.slots[w.ids[i] & Impl::kSlotMask].position = static_cast<int>(i);
  std::erase_if(w.held, [&](const Impl::HeldForce& f) { return f.body == b; });
  return Ok{};
}

Status World::set_dt(double h) {
  if (!(h > 0.0) || !std::isfinite(h)) return Error{"", 0, "simulation.dt", "must be finite and > 0"};
  impl_->settings.dt = h;
  impl_->registry.context<WorldSettings>().dt = h;
  impl_->clock = FixedStepClock(h, impl_->settings.max_substeps);
  return Ok{};
}

Status World::set_gravity(const Vec3& g) {
  if (!g.allFinite()) return Error{"", 0, "simulation.gravity", "must be finite"};
  impl_->settings.gravity = g;
  impl_->registry.context<WorldSettings>().gravity = g;
  if (RigidScenery* rs = impl_->registry.try_context<RigidScenery>(); rs && rs->world) rs->world->set_gravity(g);
  for (Entity e : impl_->bodies) wake_body(impl_->registry, e);  // what rested no longer does
  return Ok{};
}

Status World::set_max_substeps(int n) {
  if (n < 1) return Error{"", 0, "simulation.max_substeps", "must be at least 1"};
  impl_->settings.max_substeps = n;
  impl_->registry.context<WorldSettings>().max_substeps = n;
  impl_->clock = FixedStepClock(impl_->settings.dt, n);
  return Ok{};
}

Status World::set_thread_count(int threads) {
  if (threads < 0) return Error{"", 0, "", "the thread count must be >= 0 (0: OpenMP's default)"};
  impl_->threads = threads;
  return Ok{};
}

int World::thread_count() const { return impl_->threads; }

// --- render read-back ------------------------------------------------------------------------

int World::surface_vertex_count(BodyId b) const {
  const RenderSurface& s = surface(b);
  return s.embedding ? s.point_count : static_cast<int>(s.vertices.size());
}

int World::surface_triangle_count(BodyId b) const { return static_cast<int>(surface(b).triangles.size()); }

namespace {

Error small_buffer(const char* what, std::size_t need, std::size_t have) {
  return Error{"", 0, "", std::string(what) + ": the buffer holds " + std::to_string(have) + " values, " +
                              std::to_string(need) + " are needed"};
}

}  // namespace

Status World::copy_surface_indices(BodyId b, std::span<std::uint32_t> out) const {
  if (impl_->pos(b) < 0) return bad_body(b);
  const auto& tris = surface(b).triangles;
  if (out.size() < 3 * tris.size()) return small_buffer("copy_surface_indices", 3 * tris.size(), out.size());
  for (std::size_t t = 0; t < tris.size(); ++t)
    for (int k = 0; k < 3; ++k) out[3 * t + k] = static_cast<std::uint32_t>(tris[t][static_cast<std::size_t>(k)]);
  return Ok{};
}

Result<const Mat3X*> World::Impl::read_back(const World& world, BodyId b, std::size_t floats, const char* what) {
  const int p = pos(b);
  if (p < 0) return bad_body(b);
  const std::size_t n = static_cast<std::size_t>(world.surface_vertex_count(b));
  if (floats < 3 * n) return small_buffer(what, 3 * n, floats);
  if (render_positions.size() < bodies.size()) render_positions.resize(bodies.size());
  Mat3X& x = render_positions[static_cast<std::size_t>(p)];
  world.surface_positions(b, x);
  return &x;
}

Status World::write_surface_positions(BodyId b, std::span<float> out) const {
  auto x = impl_->read_back(*this, b, out.size(), "write_surface_positions");
  if (!x.ok()) return x.error();
  const Mat3X& X = *x.value();
  for (Eigen::Index i = 0; i < X.cols(); ++i)
    for (int k = 0; k < 3; ++k) out[static_cast<std::size_t>(3 * i + k)] = static_cast<float>(X(k, i));
  return Ok{};
}

Status World::write_surface_normals(BodyId b, std::span<float> out) const {
  auto x = impl_->read_back(*this, b, out.size(), "write_surface_normals");
  if (!x.ok()) return x.error();
  const Mat3X& X = *x.value();
  if (impl_->render_normals.size() < impl_->bodies.size()) impl_->render_normals.resize(impl_->bodies.size());
  Mat3X& nrm = impl_->render_normals[static_cast<std::size_t>(impl_->pos(b))];
  // Area-weighted vertex normals: the sum of the (unnormalised) face normals around a vertex.
  nrm.setZero(3, X.cols());
  for (const auto& t : surface(b).triangles) {
    const Vec3 a = X.col(t[0]), e1 = X.col(t[1]) - a, e2 = X.col(t[2]) - a;
    const Vec3 fn = e1.cross(e2);
    for (int v : t) nrm.col(v) += fn;
  }
  for (Eigen::Index i = 0; i < nrm.cols(); ++i) {
    const double len = nrm.col(i).norm();
    const Vec3 u = len > 0.0 ? Vec3(nrm.col(i) / len) : Vec3::UnitZ();
    for (int k = 0; k < 3; ++k) out[static_cast<std::size_t>(3 * i + k)] = static_cast<float>(u[k]);
  }
  return Ok{};
}

int World::contacts(BodyId b, std::span<ContactPoint> out) const {
  const int p = impl_->pos(b);
  if (p < 0) return 0;
  const auto& list = impl_->registry.get<StepForces>(impl_->bodies[p]).contacts;
  const std::size_t n = std::min(out.size(), list.size());
  const RigidWorld* rw = rigid_world(impl_->registry);  // contacts exist only with one
  for (std::size_t i = 0; i < n; ++i) {
    const VertexContact& c = list[i];
    out[i] = ContactPoint{b, rw->handle(c.rigid), c.vertex, c.x0, c.normal, c.depth, c.force * impl_->last_h};
  }
  return static_cast<int>(list.size());
}

// --- a game's Bullet world (quilt/bullet.hpp) -------------------------------------------------

namespace detail {

namespace {
Status check_scalar(std::size_t scalar_bytes) {
  if (scalar_bytes == sizeof(btScalar)) return Ok{};
  return Error{"", 0, "", "the game's Bullet uses a " + std::to_string(scalar_bytes) + "-byte btScalar; quilt is built on " +
                              std::to_string(sizeof(btScalar)) + "-byte (BT_USE_DOUBLE_PRECISION) Bullet, and their bodies cannot be shared"};
}
}  // namespace

Status attach_bullet_world(World& world, void* bullet_world, std::size_t scalar_bytes, BulletStepping stepping) {
  if (auto st = check_scalar(scalar_bytes); !st.ok()) return st;
  RigidScenery* rs = world.registry().try_context<RigidScenery>();
  if (!rs || !rs->world)
    return Error{"", 0, "", "attach_bullet_world: create the World with CreateOptions::rigid_scenery = true "
                            "(its bodies need contact proxies)"};
  if (rs->world->body_count() > 0)
    return Error{"", 0, "", "attach_bullet_world: the World has rigid bodies of its own already"};
  auto* bw = static_cast<btDiscreteDynamicsWorld*>(bullet_world);
  const btVector3 g = bw->getGravity();
  const Vec3 mine = world.settings().gravity;
  if (Vec3(g.x(), g.y(), g.z()) != mine)
    return Error{"", 0, "", "attach_bullet_world: the Bullet world's gravity differs from the World's "
                            "(set them equal; quilt couples rigid bodies with its own)"};
  auto attached = RigidWorld::attach(bw, stepping == BulletStepping::Quilt);
  if (!attached.ok()) return attached.error();
  rs->world = std::make_shared<RigidWorld>(std::move(attached.value()));
  return Ok{};
}

Result<RigidId> adopt_bullet_body(World& world, void* body, std::size_t scalar_bytes, const std::string& name) {
  if (auto st = check_scalar(scalar_bytes); !st.ok()) return st.error();
  RigidScenery* rs = world.registry().try_context<RigidScenery>();
  if (!rs || !rs->world) return Error{"", 0, "", "adopt_bullet_body: attach a Bullet world first"};
  auto slot = rs->world->adopt(static_cast<btRigidBody*>(body), name);
  if (!slot.ok()) return slot.error();
  return rs->world->handle(slot.value());
}

}  // namespace detail

}  // namespace quilt
