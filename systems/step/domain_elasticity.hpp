// Stage 2a of DESIGN §1: each domain's internal elastic force and reduced stiffness, exact
// (every own element), in the local frame where domain elements are rotation invariant:
//   F_int = Uᵀ f(X̂ + Uq),  K̃ = Uᵀ K U.
// K is the exact element stiffness while the unified matrix stays positive definite, and the
// PSD-projected one (Teran 2005) for a step where it does not (UnifiedSolve redoes the step).
// Deviation from DESIGN §2, which projects always: on the paper's beam (20×4×4, E = 1e7,
// h = 1/90, 20 modes) projecting every step gave 3.9% tip error against full space, the exact
// stiffness 0.48% — the projection changes the tangent of the one Newton step.
// Cubature (the next stage of the project) replaces the sum over all elements.
#pragma once
#include <vector>

#include "quilt/components/domain_forces.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Below this many elements a body's domains are evaluated on one thread.
inline constexpr std::size_t kParallelBodyElements = 1024;

/// Sizes every domain's force vector, stiffness pattern and products once.
void init_domain_forces(const SubspaceModel& model, std::vector<DomainRef>& domains, WriteKey<DomainForces> key);

/// A full-space domain's basis (full_space_domain_basis, one entry per column): the column of
/// each row's entry, −1 for a pinned dof, and the entry (1/√m) — DomainForces::dof_column/scale.
void full_space_dof_columns(const Eigen::Ref<const MatX>& U, std::vector<int>& column, VecX& scale);

/// Local positions, F_int, K̃ (when `stiffness`; element stiffness PSD-projected when
/// `project`) and energy of every domain, at each domain's ReducedState; a full-space domain's
/// (positions, forces, stiffness) at its predicted positions when `prediction` has h > 0
/// (`start_positions` then keeps them at q, and `energy` is taken there).
void evaluate_domain_elasticity(const SubspaceModel& model, std::vector<DomainRef>& domains,
                                bool stiffness, bool project, WriteKey<DomainForces> key,
                                const FullSpacePrediction& prediction = {});

/// For each stored entry (i, j) of a compressed matrix with a symmetric pattern, the value
/// index of (j, i).
std::vector<int> transpose_positions(const SparseMat& K);

/// The step's prediction for a body's full-space domains under `guess` (h = 0: none).
FullSpacePrediction full_space_prediction(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                                          FullSpaceGuess guess, double h);

// reads: SubspaceModel, ReducedState, Basis, FemModel (and the rest of each domain, gathered)
// writes: DomainForces, UnifiedSystem (projection flag)
struct DomainElasticity {
  static constexpr std::string_view name = "domain_elasticity";
  static constexpr std::string_view stage = "domain dynamics";
  using reads = Reads<SubspaceModel, ReducedState, Basis, SandwichTerms, RigidFrame, FemModel, Asleep, WorldSettings>;
  using writes = Writes<DomainForces, UnifiedSystem>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
