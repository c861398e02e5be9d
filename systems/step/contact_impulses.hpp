// Stage 6 of DESIGN §1, right after the solve: each rigid contact's force on a subspace body
// over the step, from the solved velocities, f = kₙ(d₀ − h n·(v′ − u′))n + D(u′ − v′) with
// v′ = G_k Q′ and the step-start G_k the solve used: exactly the force the linear system
// applied, so the reaction RigidDynamics sends to Bullet conserves momentum to round-off.
// Fixed here, before the momentum correction changes Q′ by a common spin: the correction then
// accounts for these impulses (their torque about the body's centre of mass) instead of
// changing them, and the body and the rigid body exchange the same impulse, arm for arm.
// Full-space bodies set their contact forces in their own Newton solve.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// The force of contact `c` on a domain of the body with unified velocities `solution`.
Vec3 contact_force(const VertexContact& c, const DomainRef& d, const VecX& solution, double h);

// reads: SubspaceModel, UnifiedSystem, the domains · writes: StepForces (contact forces)
struct ContactImpulses {
  static constexpr std::string_view name = "contact_impulses";
  static constexpr std::string_view stage = "contact";
  using reads = Reads<SubspaceModel, UnifiedSystem, Basis, SandwichTerms, RigidFrame, ReducedState, DomainForces, Asleep>;
  using writes = Writes<StepForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
