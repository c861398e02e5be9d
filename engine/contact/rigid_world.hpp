// RigidWorld: the Bullet side of rigid–deformable coupling. Owns a btDiscreteDynamicsWorld
// built from the scene's `[[rigid]]` entries; quilt's contact stage asks it where its points
// touch rigid shapes (query_points), pushes back with apply_force, and steps it once per quilt
// step. Bullet stays out of this header so only rigid_world.cpp needs its include paths.
#pragma once
#include <cstdint>
#include <Eigen/Geometry>
#include <array>
#include <memory>
#include <string>
#include <vector>

#include "quilt/engine/error.hpp"
#include "quilt/engine/io/rigid_desc.hpp"
#include "quilt/engine/math/types.hpp"

class btDiscreteDynamicsWorld;
class btRigidBody;

namespace quilt {

/// Where a body is and how it moves: `position` is the centre of mass (the shape's centre).
struct RigidPose {
  Vec3 position = Vec3::Zero();
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  Vec3 velocity = Vec3::Zero();          ///< m/s, of the centre of mass
  Vec3 angular_velocity = Vec3::Zero();  ///< rad/s, world frame
};

/// A query point penetrating a rigid shape, or outside it by less than the query's margin.
struct PointContact {
  int point = -1;  ///< column of the queried points
  int rigid = -1;  ///< RigidWorld body index (scene order)
  Vec3 normal =
      Vec3::UnitZ();   ///< unit outward normal of the shape (gradient of its signed distance)
  double depth = 0.0;  ///< −signed distance: > 0 inside by that much, < 0 outside
  Vec3 rigid_point = Vec3::Zero();     ///< closest point on the shape's surface, world
  Vec3 rigid_velocity = Vec3::Zero();  ///< velocity of the body's material at rigid_point
};

class RigidWorld {
 public:
  /// Builds the bodies in `bodies` order (that order is the body index). Static: mass 0, and
  /// every plane and mesh. Errors name `rigid.<name>.<key>` (`simulation.gravity` for gravity);
  /// notes about meshes (open, re-oriented, degenerate triangles) go to `warnings`.
  static Result<RigidWorld> create(const std::vector<RigidDesc>& bodies, const Vec3& gravity,
                                   Warnings& warnings);

  /// A game's own Bullet world, not owned: bodies added with add() join it (and leave it with
  /// quilt), its own bodies take part once adopt()ed. `quilt_steps`: step() advances it after
  /// applying quilt's reactions; otherwise only the reactions are applied and the game steps
  /// its world itself (stepSimulation(h, 0, h) right after quilt's step reproduces quilt's own
  /// stepping bit for bit). The world must outlive this RigidWorld.
  static Result<RigidWorld> attach(btDiscreteDynamicsWorld* world, bool quilt_steps);
  /// Takes part a body the game made and keeps (box, sphere, capsule along z or static plane):
  /// quilt reads its shape, mass and pose, applies its contact reactions, and never deletes or
  /// removes it. Sets DISABLE_DEACTIVATION on it. Returns its slot.
  Result<int> adopt(btRigidBody* body, const std::string& name);
  Vec3 gravity() const;

  RigidWorld(RigidWorld&&) noexcept;
  RigidWorld& operator=(RigidWorld&&) noexcept;
  RigidWorld(const RigidWorld&) = delete;
  RigidWorld& operator=(const RigidWorld&) = delete;
  ~RigidWorld();

  /// Bodies live in slots (the `int body` of every query below): create's bodies in its order,
  /// then each added or adopted body in the slot a removed one left (the most recent first), or
  /// a new one. Outside the world a body is named by a handle, slot | generation << kSlotBits;
  /// removing a body bumps its slot's generation, so its old handles name nothing even once
  /// the slot is reused. create's bodies have generation 0: their handles are their slots.
  static constexpr int kSlotBits = 20;
  static constexpr int kSlotMask = (1 << kSlotBits) - 1;
  static constexpr std::uint32_t kGenerationMask = (1u << (31 - kSlotBits)) - 1;

  /// Adds a body in a free slot (or a new one) and returns the slot. Errors as create's.
  Result<int> add(const RigidDesc& desc, Warnings& warnings);
  /// Takes a body out of the simulation; its slot is freed (a later add reuses it) and names
  /// no body until then: alive() is false, queries skip it, pose() is the default.
  Status remove(int body);
  bool alive(int body) const;
  /// The live body's handle (−1 for a free slot), and the slot a handle names (−1 when stale).
  int handle(int slot) const;
  int slot(int handle) const;
  int live_count() const;
  /// Kinematic bodies (RigidDesc::kinematic) move by the velocity set here (or by set_pose),
  /// carried over each step; they push dynamic and deformable bodies and feel nothing.
  Status set_kinematic_motion(int body, const Vec3& velocity, const Vec3& angular_velocity);
  bool is_kinematic(int body) const;
  void set_gravity(const Vec3& g);

  int body_count() const;                   ///< slots (live bodies and freed slots)
  int find(const std::string& name) const;  ///< body index, or -1
  const RigidDesc& desc(int body) const;    ///< as given to create (plane normal normalised)
  bool is_dynamic(int body) const;

  /// Sleeping (a deformable body's island, components/sleep.hpp): a dynamic body put to sleep
  /// stops with zero velocity, and Bullet neither integrates it nor applies forces to it until
  /// set_asleep(false), or until Bullet wakes it because an awake body touched it — then
  /// asleep() is false again. Ignored for static, kinematic and removed bodies.
  void set_asleep(int body, bool asleep);
  bool asleep(int body) const;
  /// World-axis bounds of the shape at its pose; a plane's are unbounded.
  void bounds(int body, Vec3& lo, Vec3& hi) const;

  RigidPose pose(int body) const;
  double mass(int body) const;           ///< kg; 0 for static bodies
  Mat3 world_inertia(int body) const;    ///< kg·m² about the centre, world axes, at the current pose
  /// Teleports a body (replays, rollback). The body's cached contacts are dropped, so the next
  /// step does not warm-start from the old configuration. Static bodies keep zero velocity;
  /// a pose with non-finite values or a zero quaternion is ignored.
  void set_pose(int body, const RigidPose& pose);

  /// Adds `force` (N) acting at `world_point` (both force and torque about the centre of mass)
  /// until the next step. Ignored for static bodies and for non-finite input.
  void apply_force(int body, const Vec3& force, const Vec3& world_point);

  /// Exactly one Bullet step of `dt` (symplectic Euler: v += a·dt, then x += v·dt), then
  /// clears the applied forces. A non-positive or non-finite `dt` does nothing.
  void step(double dt);

  /// Each moving body's orientation made that of a unit quaternion, which pose() then returns:
  /// a pose read here and set in another world gives it the same basis bit for bit (Bullet
  /// integrates a matrix, whose trip through a quaternion is not exact). step() does it after
  /// Bullet's step; a world a game steps itself has it done at the next quilt step's start.
  void canonicalize_orientations();

  /// Every (point, body) pair whose signed distance is below `margin`, ordered by body then
  /// point; `out` is cleared first and is the only allocation once its capacity suffices.
  /// Non-finite points and a non-finite margin give no contacts. Meshes use their nearest
  /// triangle; inside/outside comes from angle-weighted pseudo-normals, exact for closed meshes.
  void query_points(const Eigen::Ref<const Mat3X>& points, double margin, std::vector<PointContact>& out) const;

  /// The shape as outward-wound triangles at its current pose, for rendering. A plane is a
  /// square of side `plane_extent` centred at the point of the plane nearest `plane_center`.
  void surface_triangles(int body, Mat3X& positions, std::vector<std::array<int, 3>>& triangles,
                         double plane_extent, const Vec3& plane_center) const;

  // Totals over the dynamic bodies.
  double kinetic_energy() const;  ///< J, translation and rotation
  Vec3 linear_momentum() const;   ///< kg·m/s
  Vec3 angular_momentum() const;  ///< kg·m²/s, about the world origin

 private:
  struct Impl;
  explicit RigidWorld(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace quilt
