// quilt's embedding API: a World holds the bodies of one scene and steps them with a fixed
// time step h. World::step() performs exactly one step; advance(frame_dt) runs the fixed-step
// clock for a game loop. Forces queued between steps are consumed by the next step.
// Not thread-safe: call from one thread (quilt parallelises inside a step).
#pragma once
#include <array>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/engine/math/types.hpp"
#include "quilt/engine/step_status.hpp"
#include "quilt/world_settings.hpp"
#include "quilt/world_state.hpp"

namespace quilt {

class Registry;
class Scheduler;
struct RenderSurface;

/// Index of a body in the world (0-based, in scene order).
using BodyId = int;

struct ProbeSample {
  std::string body, probe;
  Vec3 position;  ///< m
};

struct WorldStats {
  std::int64_t steps = 0;
  std::int64_t failed_steps = 0;
  std::int64_t clamped_steps = 0;
  std::int64_t unconverged_steps = 0;
  int last_newton_iterations = 0;  ///< summed over bodies, last step
  std::int64_t newton_iterations = 0;  ///< summed over bodies and successful steps
};

/// Where the bake cache of one body of a scene lives: BAKE_DIR/<scene stem>.<body>.qbake.
std::string bake_cache_path(const SceneDesc& scene, const BodyDesc& body);

/// Options for building a world.
struct CreateOptions {
  bool force_bake = false;  ///< rebuild bakes even when the cache is valid
  /// Called during long bakes with (body name, stage, fraction of the body's bake done).
  std::function<void(const std::string&, const std::string&, double)> bake_progress;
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

  int body_count() const;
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
  /// The body's render surface: triangles over a subset of its vertices (boundary faces).
  const RenderSurface& surface(BodyId) const;
  /// Positions of the surface vertices only (3 × surface(b).vertices.size()), m; `out` is
  /// resized once and reused, so a game loop allocates nothing per frame.
  void surface_positions(BodyId, Mat3X& out) const;
  /// Queue a force (N) on one vertex for the next step only. False if out of range.
  bool apply_vertex_force(BodyId, int vertex, const Vec3& force);
  /// Replace a body's positions and velocities (3n each), e.g. to start from a bent shape.
  bool set_state(BodyId, const VecX& x, const VecX& v);

  /// The dynamic state (time, every domain's frame and q, full-space x and v). Restoring it
  /// and stepping gives bit-identical results to never having left it.
  WorldState state() const;
  /// Restores a state() of this world (or of a world built from the same scene). Rebuilds the
  /// vertices that are read (probes, surface). Fails, changing nothing, on a layout mismatch.
  Status restore(const WorldState& state);
  /// The scene this world was built from (paths, overrides, source hash).
  const SceneDesc& scene() const;

  /// Bullet rigid bodies of the scene's [[rigid]] entries, in scene order.
  int rigid_count() const;
  int find_rigid(const std::string& name) const;  ///< -1 if absent
  /// Error when `rigid` names no rigid body of the scene.
  Result<RigidStateRecord> rigid_state(int rigid) const;
  /// The rigid body's shape as outward triangles at its current pose (a plane: a square of side
  /// `plane_extent` around the point of the plane nearest `plane_centre`).
  void rigid_surface(int rigid, Mat3X& positions, std::vector<std::array<int, 3>>& triangles,
                     double plane_extent = 10.0, const Vec3& plane_centre = Vec3::Zero()) const;
  /// Contacts of body b found at the last step's start (for tests and diagnostics).
  int contact_count(BodyId b) const;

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
