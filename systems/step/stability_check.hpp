// Instability detection for bodies in domains (after the state update): the step fails — and
// the World rolls the body back to its step-start state — when the new state is not finite or
// its energy grew by more than WorldSettings::max_energy_growth of the body's energy beyond the
// work of gravity and user forces over the step:
//   (K' + Ψ') − (K + Ψ) − h F_extᵀ Q'  >  growth · max(K + Ψ, 10⁻³ · peak, 10⁻¹² J).
// Backward Euler only dissipates, so growth is the explicit fictitious forces or the
// linearization running away — where the paper reports its instabilities. K is the exact
// kinetic energy ½ Qᵀ GᵀMG Q whichever inertia the solve uses.
#pragma once
#include "components/body.hpp"
#include "components/subspace_model.hpp"
#include "components/unified_system.hpp"
#include "engine/ecs/registry.hpp"
#include "engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Exact kinetic + elastic energy of a body's domains at their current state (evaluates every
/// element's energy; overwrites DomainForces and the coupling chunks' energies).
double evaluate_body_energy(const SubspaceModel& model, std::vector<DomainRef>& domains,
                            UnifiedSystem& sys);

// reads: Body, SubspaceModel, RigidFrame, ReducedState, WorldSettings · writes: UnifiedSystem (energies), DomainForces (scratch)
struct StabilityCheck {
  static constexpr std::string_view name = "stability_check";
  using reads = Reads<Body, SubspaceModel, RigidFrame, ReducedState>;
  using writes = Writes<UnifiedSystem, DomainForces>;
  StepStatus run(Registry& registry, const StepContext& ctx);
};

}  // namespace quilt
