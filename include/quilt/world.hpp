// quilt's embedding API: a World holds the bodies of one scene and steps them with a fixed
// time step h. World::step() performs exactly one step; advance(frame_dt) runs the fixed-step
// clock for a game loop. Forces queued between steps are consumed by the next step.
// Not thread-safe: call from one thread (quilt parallelises inside a step).
#pragma once
#include <array>
#include <functional>
#include <map>
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/load_limits.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/engine/math/types.hpp"
#include "quilt/engine/step_status.hpp"
#include "quilt/world_settings.hpp"
#include "quilt/world_state.hpp"

namespace quilt {

class Registry;
class Scheduler;
struct RenderSurface;

/// A checked handle to a deformable body. The bodies of a scene are 0, 1, 2 ... in scene
/// order; a body removed with remove_body() leaves its id invalid for good (a generation count
/// in the id's high bits), even when add_body() reuses its slot. -1 is never a body.
using BodyId = int;
/// A rigid body's handle (World::add_rigid, find_rigid): slot | generation << 20.
using RigidId = int;

/// One vertex–rigid contact of the last step (World::contacts).
struct ContactPoint {
  BodyId body = -1;
  RigidId rigid = -1;           ///< the rigid body
  int vertex = -1;              ///< body vertex
  Vec3 point = Vec3::Zero();    ///< the vertex at the step start, m
  Vec3 normal = Vec3::UnitZ();  ///< out of the rigid shape
  double depth = 0.0;           ///< penetration at the step start, m
  Vec3 impulse = Vec3::Zero();  ///< on the body over the step (the substep, see contacts()), N·s
};

struct ProbeSample {
  std::string body, probe;
  Vec3 position;  ///< m
};

struct WorldStats {
  std::int64_t steps = 0;
  std::int64_t failed_steps = 0;
  std::int64_t clamped_steps = 0;
  std::int64_t unconverged_steps = 0;
  /// Steps whose contacts outgrew the capacity reserved at creation (each such step allocates).
  std::int64_t contact_overflow_steps = 0;
  int last_newton_iterations = 0;  ///< summed over bodies, last step
  int sleeping_bodies = 0;         ///< after the last step ([body.sleep])
  std::int64_t newton_iterations = 0;  ///< summed over bodies and successful steps
  std::int64_t level_switches = 0;     ///< detail levels changed (World::set_level, policy, events)
  std::int64_t deferred_level_steps = 0;  ///< steps a coarser level waited for its dropped modes to calm
  std::int64_t spin_substeps = 0;  ///< substeps beyond one per step, taken for fast spins ([solver] max_turn)
};

/// One detail level of a body ([body.budget] levels): what its budget chose and predicts.
struct LevelInfo {
  double target = 0.0;           ///< its error budget
  std::vector<int> modes;        ///< per domain (0: rigid)
  int newton_iterations = 1;
  bool cubature = false;
  double cubature_tolerance = 0.0;
  double predicted_error = 0.0;  ///< on the budget protocol, against full space
  double predicted_ms = 0.0;     ///< median ms/step where it was searched
};

/// A body's bake caches (World::bake_files). They are named by a hash of what they hold, not
/// by the scene: "<body>.<16 hex digits>.qbake" covers the placed mesh, material, pins and
/// attachments, the partition it gives and the basis settings; ".qcub" covers those bases
/// and the cubature settings. A copy of a scene, or a variant that changes only its steps,
/// camera, probes, contacts or rigid scenery, finds the bake again; a changed body bakes anew
/// beside the old files (remove stale ones by hand).
struct BakeFiles {
  std::string bases;      ///< .qbake file name, the key of CreateOptions::bakes; empty: no domains
  std::string cubature;   ///< .qcub file name; empty: no cubature
  std::string budget;     ///< .qbudget file name ([body.budget]: level 0's choice); empty: no budget
  std::string directory;  ///< the scene's bake folder (files not given in memory live there); empty: none
  /// [body.budget] levels: each coarser level's own .qbudget, .qbake and .qcub (level 1 first).
  struct Level {
    std::string budget, bases, cubature;
  };
  std::vector<Level> levels;
  /// Every file name above that is set, once (levels with the same modes share their bases):
  /// what a game ships for this body.
  std::vector<std::string> all() const {
    std::vector<std::string> out;
    auto add = [&](const std::string& f) {
      bool seen = f.empty();
      for (const std::string& o : out) seen = seen || o == f;
      if (!seen) out.push_back(f);
    };
    add(bases), add(cubature), add(budget);
    for (const Level& l : levels) add(l.budget), add(l.bases), add(l.cubature);
    return out;
  }
};

/// Options for building a world.
struct CreateOptions {
  bool force_bake = false;  ///< rebuild bakes even when the cache is valid
  /// Called during long bakes with (body name, stage, fraction of the body's bake done).
  std::function<void(const std::string&, const std::string&, double)> bake_progress;
  /// Build the Bullet world even when the scene has no [[rigid]], so that rigid bodies can be
  /// added later with add_rigid() (bodies then carry contact proxies from the start).
  bool rigid_scenery = false;
  /// Bake caches the game holds in memory (read from its asset pack), by file name as `quilt
  /// bake` writes and prints them (BakeFiles: "<body>.<key>.qbake" and ".qcub"). A body whose
  /// bake is here reads it instead of the bake folder, and writes nothing; a corrupt one is
  /// rebuilt with a warning, as a file would be.
  std::map<std::string, std::string> bakes;
  /// Mesh sizes refused before anything is allocated for them (files, generated boxes).
  LoadLimits limits;
};

/// What World::cut did.
struct CutResult {
  int domain = -1;            ///< the full-space domain that was cut
  int separated_faces = 0;    ///< tet faces parted
  int new_vertices = 0;       ///< vertex copies made: body vertex ids from the old count on
  std::vector<int> pieces;    ///< vertex count of each connected piece of the body, largest first
  std::string warning;        ///< non-empty when the cut parted nothing (then nothing changed)
};

/// A cut that parted faces, as World::cut_log keeps it (what a replay records).
struct CutEvent {
  std::int64_t step = 0;  ///< steps taken before it: it acts from the next step on
  double time = 0.0;      ///< s
  BodyId body = -1;
  Vec3 point = Vec3::Zero(), normal = Vec3::UnitX();
  double radius = 0.0;
  CutResult result;       ///< what it parted, and the pieces it left
};

class World {
 public:
  /// Builds a world from a parsed scene: loads meshes, applies pins and probes, bakes.
  static Result<std::unique_ptr<World>> create(const SceneDesc& scene, Warnings& warnings,
                                               const CreateOptions& options = {});
  /// load_scene + create.
  static Result<std::unique_ptr<World>> load(const std::string& scene_path,
                                             const std::vector<std::string>& overrides,
                                             Warnings& warnings);
  ~World();
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  /// Exactly one step of h = settings().dt. On failure the state stays at the step start.
  StepStatus step();
  /// Game-loop entry: accumulates frame_dt (s) and takes up to max_substeps steps of h.
  /// Returns the merged status; `interpolation_alpha()` gives the leftover fraction of h.
  StepStatus advance(double frame_dt);
  double interpolation_alpha() const;

  // --- editing between steps (may allocate; never call from inside a step) ---------------
  /// Builds a body as a scene's [[body]] would be (mesh from a file, a generated box or
  /// desc.mesh.tets in memory; pins, domains, bake, cubature) and adds it at rest (or with
  /// desc.initial's velocity). Names are unique. On error the world is unchanged.
  Result<BodyId> add_body(const BodyDesc& desc, Warnings& warnings);
  /// Removes a body, its contacts and held forces; its id stops naming anything.
  Status remove_body(BodyId body);
  Status set_dt(double h);              ///< s, > 0; the accumulator restarts
  Status set_gravity(const Vec3& g);    ///< m/s², also for the rigid bodies
  Status set_max_substeps(int n);       ///< fixed steps per advance() at most, >= 1
  /// OpenMP threads inside this world's steps (set around each step and restored after);
  /// 0: OpenMP's default. Results are bit-identical for the same thread count.
  Status set_thread_count(int threads);
  int thread_count() const;

  int body_count() const;               ///< live bodies
  std::vector<BodyId> body_ids() const; ///< live bodies, in the order they were added
  BodyId find_body(const std::string& name) const;  ///< -1 if absent
  /// Every accessor below takes any BodyId: an id that names no body gives an empty result
  /// (empty name, 0 vertices, 3 × 0 matrices, an empty surface, false) and never throws.
  bool has_body(BodyId) const;
  const std::string& body_name(BodyId) const;
  int vertex_count(BodyId) const;
  /// Current vertex positions (3 × n), m.
  Mat3X positions(BodyId) const;
  /// Current vertex velocities (3 × n), m/s.
  Mat3X velocities(BodyId) const;
  double mass(BodyId) const;             ///< kg, the lumped vertex masses' sum
  Vec3 linear_momentum(BodyId) const;    ///< Σ mᵢ vᵢ, kg·m/s
  /// The body's render surface: triangles over a subset of its vertices (boundary faces).
  const RenderSurface& surface(BodyId) const;
  /// Positions of the surface vertices only (3 × surface(b).vertices.size()), m; `out` is
  /// resized once and reused, so a game loop allocates nothing per frame.
  void surface_positions(BodyId, Mat3X& out) const;
  /// Surface read-back for a renderer, into the caller's buffers without allocating (after
  /// the first call per body): the index buffer (3 per triangle, into the surface vertices),
  /// positions as float x y z (m) and unit area-weighted vertex normals. Errors on a bad id or
  /// a buffer smaller than 3 × surface_triangle_count / surface_vertex_count values.
  int surface_vertex_count(BodyId) const;
  int surface_triangle_count(BodyId) const;
  Status copy_surface_indices(BodyId, std::span<std::uint32_t> out) const;
  Status write_surface_positions(BodyId, std::span<float> out) const;
  Status write_surface_normals(BodyId, std::span<float> out) const;

  /// A force (N) on one vertex: for the next step only (duration 0), or held over every step
  /// that starts within `duration` seconds of simulated time, across the sub-steps of frames.
  Status apply_vertex_force(BodyId, int vertex, const Vec3& force, double duration = 0.0);
  /// An impulse (N·s) on one vertex, delivered as impulse / h over the next step.
  Status apply_vertex_impulse(BodyId, int vertex, const Vec3& impulse);
  /// Drops the body's queued and held forces.
  void clear_forces(BodyId);
  /// Replace a body's positions and velocities (3n each), e.g. to start from a bent shape.
  /// Sleeping ([body.sleep]): a body still for long enough, with the dynamic rigid bodies
  /// resting on it, leaves the step until a moving rigid body reaches it, a user force, a
  /// state change or an edit of the rigid scenery wakes it (or wake()). sleep() puts it to
  /// sleep now, whatever its motion (its velocities are zeroed).
  Status wake(BodyId);
  Status sleep(BodyId);
  bool asleep(BodyId) const;
  Status set_state(BodyId, const VecX& x, const VecX& v);
  /// Cuts the body (paper §7): inside the disc of `radius` (0: the whole plane) through `point`
  /// with `normal` (world coordinates, now), the faces between tets of the full-space domain
  /// nearest `point` whose centroids lie on opposite sides are parted, and each vertex on them
  /// is split into one copy per group of its tets still joined through faces. Copies take
  /// their original's position and velocity (mass and momenta are unchanged); the surface
  /// gains the cut faces; vertex ids below the old count keep naming the same vertices. Refused,
  /// changing nothing, when the point lies in a subspace domain or the disc would part a
  /// subspace domain's tets (a subspace basis spans the uncut mesh only). Wakes the body.
  /// States saved before a cut no longer restore (the layout changed).
  /// The scene's [[events]] cuts are made this way at the start of the first step at or after
  /// their time (a refused one fails that step, flag EventRefused, before it runs).
  Result<CutResult> cut(BodyId, const Vec3& point, const Vec3& normal, double radius = 0.0);
  /// Every cut so far that parted faces, in order.
  const std::vector<CutEvent>& cut_log() const;

  /// Detail levels ([body.budget] levels = [e₀, e₁, ...], finest first): nested models, all
  /// built at load. A finer level applies now and exactly (q is extended with zeros); a
  /// coarser one takes the state closest in the energy norm, now if that changes the body's
  /// exact energy by at most [body.budget] level_energy_share (1%) of its elastic and kinetic
  /// energy, else at the start of the first step where it does (requested_level says it waits;
  /// WorldStats count the waiting steps). Returns whether it applied now.
  /// The scene's [[events]] action = "level" and the distance policy act the same way.
  Result<bool> set_level(BodyId, int level);
  int level(BodyId) const;             ///< the body's current level (0 without levels)
  int level_count(BodyId) const;       ///< 0: the body has no levels
  int requested_level(BodyId) const;   ///< a coarser level waiting (−1: none)
  Result<LevelInfo> level_info(BodyId, int level) const;
  /// The distance policy: each step, a body with [body.budget] level_distances takes the level
  /// its centre's distance to `point` gives (e.g. the camera; leaving a level takes 10% past
  /// its distance). Off until set, and again after clear_detail_point().
  void set_detail_point(const Vec3& point);
  void clear_detail_point();

  /// The dynamic state (time, every domain's frame and q, full-space x and v). Restoring it
  /// and stepping gives bit-identical results to never having left it.
  WorldState state() const;
  /// Restores a state() of this world (or of a world built from the same scene). Rebuilds the
  /// vertices that are read (probes, surface). Fails, changing nothing, on a layout mismatch.
  Status restore(const WorldState& state);
  /// The body's bake cache files (empty names for a bad id or a body without them).
  BakeFiles bake_files(BodyId) const;
  /// The scene this world was built from (paths, overrides, source hash).
  const SceneDesc& scene() const;

  /// Rigid bodies are named by RigidId handles, slot | generation << 20: the scene's [[rigid]]
  /// entries are 0, 1, 2, ... in scene order; an added body takes a removed one's slot with its
  /// generation bumped, so a removed body's id never names a body again (as BodyId).
  int rigid_count() const;              ///< live rigid bodies
  std::vector<RigidId> rigid_ids() const;  ///< live rigid bodies, by slot
  bool has_rigid(RigidId rigid) const;
  /// As given (a scene's [[rigid]] entry, add_rigid's desc, or what adopt read); null when
  /// `rigid` names no body.
  const RigidDesc* rigid_desc(RigidId rigid) const;
  /// Adds a static, dynamic or kinematic (desc.kinematic) rigid body; needs rigid scenery
  /// (a [[rigid]] in the scene or CreateOptions::rigid_scenery). Returns its id.
  Result<RigidId> add_rigid(const RigidDesc& desc, Warnings& warnings);
  /// Removes a rigid body (refused while a body is attached to it); the last step's contacts
  /// with it are dropped.
  Status remove_rigid(RigidId rigid);
  /// A kinematic body's velocity (m/s) and angular velocity (rad/s) from now on; each step
  /// moves it by them. Its pose can be set with set_rigid_state.
  Status move_kinematic(RigidId rigid, const Vec3& velocity, const Vec3& angular_velocity);
  /// Teleports a rigid body (pose and, for dynamic and kinematic bodies, velocity).
  Status set_rigid_state(RigidId rigid, const RigidStateRecord& state);
  RigidId find_rigid(const std::string& name) const;  ///< -1 if absent
  /// Error when `rigid` names no rigid body.
  Result<RigidStateRecord> rigid_state(RigidId rigid) const;
  /// The rigid body's shape as outward triangles at its current pose (a plane: a square of side
  /// `plane_extent` around the point of the plane nearest `plane_centre`).
  void rigid_surface(RigidId rigid, Mat3X& positions, std::vector<std::array<int, 3>>& triangles,
                     double plane_extent = 10.0, const Vec3& plane_centre = Vec3::Zero()) const;
  /// Contacts of body b found at the last step's start (for tests and diagnostics).
  int contact_count(BodyId b) const;
  /// The last step's contacts of body b, as many as fit in `out`; returns how many there were.
  /// A step taken in substeps for a fast spin ([solver] max_turn) reports its last substep's.
  int contacts(BodyId b, std::span<ContactPoint> out) const;

  std::vector<ProbeSample> probe_samples() const;
  const WorldSettings& settings() const;
  double time() const;
  const WorldStats& stats() const;
  /// Per-system timing table (paper Table 3 style).
  std::string timing_table() const;
  const Scheduler& scheduler() const;
  /// Forget the timings so far (e.g. after warm-up steps).
  void reset_timings();
  /// Internals for systems-level code (analyses, tests): the ECS registry and body entities
  /// (a null Entity for a bad id).
  Registry& registry();
  Entity entity(BodyId) const;

 private:
  World();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace quilt
