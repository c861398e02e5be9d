// Stage 5 of DESIGN §1: factorization and solve of the unified system, A Q' = b.
// Block Cholesky in an order that follows domain connectivity (default; no fill on a tree of
// domains), the Schur complement of full-space domains (their sparse block eliminated first;
// the default with them), CHOLMOD on the same block-sparse matrix (for comparison), or dense LU
// (for the asymmetric A of non-uniform cubature). If A built from the exact element stiffness does not
// factor, the step's stiffness is rebuilt PSD-projected and factored again. Method twostep solves the rigid rows first with the
// deformation frozen, then the deformation rows with the new rigid velocities (paper §4.3).
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/basis.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

/// Symbolic analysis of the body's block pattern (domains and every coupling group).
void analyze_unified_system(const SubspaceModel& model, UnifiedSystem& sys);

/// The Schur solver's pattern: subspace domains leading, full-space domains trailing (false
/// without full-space domains, or before analyze_unified_system).
bool unified_schur_pattern(const SubspaceModel& model, const UnifiedSystem& sys, SchurPattern& pattern);

/// Factorizes sys.A with the model's solver. False if it is not positive definite.
bool factorize_unified(const SubspaceModel& model, UnifiedSystem& sys);
/// x = A⁻¹ rhs with the last factorization.
void solve_factorized(const SubspaceModel& model, UnifiedSystem& sys, const VecX& rhs, VecX& x);

/// One linear solve of the step for the model's scheme into sys.solution. False (and a
/// message) when A cannot be factorized.
bool solve_step(const SubspaceModel& model, UnifiedSystem& sys, std::string& message);

/// Block Cholesky, CHOLMOD and dense LU on the same A (the last step's): fill-in and median
/// factorization time over `repeats` runs each (a benchmark diagnostic; allocates).
struct SolverComparison {
  int dimension = 0, blocks = 0, block_fill = 0;
  long pattern_entries = 0;  ///< entries of A the assembly's N × N passes visit (unified_pattern.hpp)
  long run_entries = 0;      ///< of them, those between full-space dofs
  int pattern_runs = 0;      ///< the column runs that hold those
  long block_factor_nonzeros = 0, cholmod_factor_nonzeros = 0;
  double block_ms = 0, cholmod_ms = 0, lu_ms = 0;  ///< factorization + one solve, median
  double max_difference = 0;  ///< largest |x_cholmod − x_block| / |x_block|∞
  /// With full-space domains (else schur_ms < 0): the Schur complement's factor + solve, the
  /// subspace columns coupled to the sparse block, both factors' nonzeros, |x_schur − x_block|.
  double schur_ms = -1, schur_difference = 0;
  int schur_columns = 0;
  long schur_factor_nonzeros = 0;
};
SolverComparison compare_reduced_solvers(const SubspaceModel& model, UnifiedSystem& sys, int repeats);

// reads: Body, SubspaceModel, FemModel, RigidFrame, ReducedState, ContactProxies, RigidScenery
// writes: UnifiedSystem (factorization, solution), DomainForces (on the projection fallback),
// StepForces (contact impulses and friction states)
struct UnifiedSolve {
  static constexpr std::string_view name = "unified_solve";
  static constexpr std::string_view stage = "factorization";
  using reads = Reads<Body, SubspaceModel, FemModel, RigidFrame, ReducedState, Basis, SandwichTerms, ContactProxies,
                      Asleep, WorldSettings, RigidScenery>;
  using writes = Writes<UnifiedSystem, DomainForces, StepForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
