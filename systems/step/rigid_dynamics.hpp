// The Bullet side of the step (DESIGN §1: Bullet's rigid world steps inside the same scheduler
// with the same dt): each contact's end-of-step force on the deformable body is applied,
// equal and opposite, to its rigid body at the contact point, then Bullet takes exactly one
// step of h. Runs last, so a failed step never advances the rigid bodies.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

// reads: StepForces, UnifiedSystem, SubspaceModel, Basis · writes: StepForces (contact forces), RigidScenery (Bullet world)
struct RigidDynamics {
  static constexpr std::string_view name = "rigid_dynamics";
  static constexpr std::string_view stage = "contact";
  using reads = Reads<UnifiedSystem, SubspaceModel, Basis, SandwichTerms, RigidFrame, ReducedState, DomainForces, Asleep>;
  using writes = Writes<StepForces, RigidScenery>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
