// Instability detection for bodies in domains (after the state update): the step fails — and
// the World rolls the body back to its step-start state — when the new state is not finite or
// its energy grew by more than WorldSettings::max_energy_growth of the body's energy beyond the
// work of gravity and user forces over the step:
//   (K' + Ψ') − (K + Ψ) − h F_extᵀ Q'  >  growth · max(K + Ψ, 10⁻³ · peak, 10⁻¹² J).
// And for the whole run: K' or K' + Ψ' > (1 + growth)(E₀ + W) fails, E₀ the energy the run
// started from (the first step after load, set_state or restore) and W the external work since:
// a slow blow-up, a few percent a step, passes the one-step bound.
// Backward Euler only dissipates, so growth is the explicit fictitious forces or the
// linearization running away — where the paper reports its instabilities. K is the exact
// kinetic energy ½ Qᵀ GᵀMG Q whichever inertia the solve uses; Ψ' is the step's quadratic
// model of the elastic energy. Deviation from an exact check: evaluating every element's
// energy again at the step end cost 30% of the step on the paper's beam (0.89 of 2.99 ms);
// a blow-up shows in the kinetic energy, which is exact here.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Exact kinetic energy ½ Qᵀ GᵀMG Q of a body's domains at their current state.
double kinetic_energy(const SubspaceModel& model, const std::vector<DomainRef>& domains);

/// The elastic energy at the step end from the step's own quadratic model (no element is
/// evaluated again): Ψ − h F_elᵀQ' + ½h² Q'ᵀK̃Q'.
double predicted_elastic_energy(const SubspaceModel& model, const UnifiedSystem& sys, double h);

// reads: Body, SubspaceModel, RigidFrame, ReducedState, WorldSettings · writes: UnifiedSystem (energies)
struct StabilityCheck {
  static constexpr std::string_view name = "stability_check";
  using reads = Reads<Body, SubspaceModel, RigidFrame, ReducedState, Basis, SandwichTerms, DomainForces, Asleep,
                      WorldSettings>;
  using writes = Writes<UnifiedSystem>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
