// The Bullet side of the step (DESIGN §1: Bullet's rigid world steps inside the same scheduler
// with the same dt): each contact's force on the deformable body over the step is applied,
// equal and opposite, to its rigid body at the contact point, then Bullet takes exactly one
// step of h. Runs last, so a failed step never advances the rigid bodies.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"

namespace quilt {

// reads: StepForces (contact forces) · writes: RigidScenery (Bullet world)
struct RigidDynamics {
  static constexpr std::string_view name = "rigid_dynamics";
  static constexpr std::string_view stage = "contact";
  using reads = Reads<StepForces, Asleep>;
  using writes = Writes<RigidScenery>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
