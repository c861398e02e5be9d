// Stage 2a of DESIGN §1: each domain's internal elastic force and reduced stiffness, exact
// (every own element), in the local frame where domain elements are rotation invariant:
//   F_int = Uᵀ f(X̂ + Uq),  K̃ = Uᵀ K U  (element stiffness PSD-projected, so K̃ ⪰ 0).
// Cubature (the next stage of the project) replaces the sum over all elements.
#pragma once
#include <vector>

#include "components/domain_forces.hpp"
#include "components/reduced_state.hpp"
#include "components/subspace_model.hpp"
#include "engine/ecs/registry.hpp"
#include "engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Elements per accumulator chunk (fixed, so sums are identical at any thread count).
inline constexpr int kElementChunk = 256;

/// Sizes the chunk accumulators of every domain of a body once.
void init_domain_forces(const SubspaceModel& model, std::vector<DomainRef>& domains);

/// Local positions, F_int, K̃ (when `stiffness`) and energy of every domain, at each
/// domain's ReducedState.
void evaluate_domain_elasticity(const SubspaceModel& model, std::vector<DomainRef>& domains,
                                bool stiffness);

// reads: SubspaceModel, ReducedState, Basis · writes: DomainForces
struct DomainElasticity {
  static constexpr std::string_view name = "domain_elasticity";
  using reads = Reads<SubspaceModel, ReducedState, Basis>;
  using writes = Writes<DomainForces>;
  StepStatus run(Registry& registry, const StepContext& ctx);
};

}  // namespace quilt
