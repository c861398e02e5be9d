// UnifiedSystem: the one linear system of a body simulated in domains (DESIGN §2 "One-step
// backward Euler"): A Q' = b over every domain's Q = [q̇; v; ω], its factorization, and the
// per-group coupling accumulators. On the body entity; rebuilt every step, allocated once.
#pragma once
#include <vector>

#include <Eigen/LU>

#include "quilt/engine/linalg/block_cholesky.hpp"
#include "quilt/engine/linalg/sparse_cholesky.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

/// One CouplingGroup's terms at the current state: H = Gᵀ K G and f = Gᵀ f_e over the group's
/// elements (and springs), in the group's owner order; plus its scratch, sized once.
struct CouplingTerms {
  int group = 0;
  MatX stiffness;   ///< (dim × dim) H, without the h² factor
  VecX force;       ///< (dim)
  double energy = 0.0;
  int clamped_elements = 0;
  VecX positions;            ///< (3 n_g) world positions of the group's vertices
  VecX vertex_force;         ///< (3 n_g)
  SparseMat vertex_stiffness;  ///< the group mesh's pattern
  MatX G;                    ///< (3 n_g × dim) velocity map of the group's vertices
  MatX KG;                   ///< (3 n_g × dim)
  /// With a cubature rule: the group vertices its elements use (the only ones whose
  /// position and G are needed), and the rule they were gathered for.
  std::vector<int> rule_vertices;
  const void* rule_of_vertices = nullptr;
};

struct UnifiedSystem {
  MatX A;         ///< (N × N) M̃ + hD̃ + h²K̃, dense storage, block-sparse content
  VecX b;         ///< (N) M̃Q + h F
  MatX mass;      ///< (N × N) M̃ at the step start (block diagonal)
  MatX damping;   ///< (N × N) D̃ = αM̃ + βK̃ + Σ G_kᵀ D_k G_k (contacts) at the step start
  MatX contact_damping;  ///< (N × N) Σ G_kᵀ D_k G_k of this step's contacts
  MatX contact_stiffness;  ///< (N × N) Σ G_kᵀ kₙ n nᵀ G_k (part of `stiffness`; the energy check leaves it out)
  MatX stiffness; ///< (N × N) K̃: domains' Uᵀ K U and coupling Gᵀ K G (for damping and Newton)
  VecX force;     ///< (N) generalized force F at the current iterate (elastic + external + fictitious)
  VecX velocity;  ///< (N) Q at the step start
  VecX solution;  ///< (N) Q'
  VecX scratch_rhs, scratch_x;  ///< (N) per-body scratch of the contact solve (sized once, reused)
  VecX external_before, force_before, external_solved, force_solved;  ///< (N) the contact passes' copies
  BlockCholesky block;
  SparseCholesky sparse{SparseBackend::Cholmod};
  SparseMat A_sparse;                  ///< block-sparse copy for the CHOLMOD comparison
  Eigen::PartialPivLU<MatX> lu;
  std::vector<CouplingTerms> coupling;  ///< one per CouplingGroup
  VecX external;  ///< (N) generalized gravity and user forces (for the energy check's work)
  VecX explicit_force;  ///< (N) fictitious and gyroscopic terms, frozen at the step start
  double start_energy = 0.0;  ///< kinetic (exact mass) + elastic at the step start, J
  double start_elastic = 0.0; ///< elastic at the step start, J
  double peak_energy = 0.0;   ///< largest start_energy seen, J
  double work_done = 0.0;     ///< external work summed over the steps that passed the check, J
  /// This step's element stiffnesses are PSD-projected (the exact ones made A indefinite,
  /// or Rayleigh β needs a PSD stiffness). Reset at each step start.
  bool project_stiffness = false;
  // Statistics of the last step.
  int projected_steps = 0;    ///< steps that fell back to the projected stiffness
  int newton_iterations = 0;
  int clamped_elements = 0;
  double end_energy = 0.0;    ///< kinetic + elastic at the step end (when checked), J
  /// Elastic energy evaluated at the step end, set when Newton iterated past the first step
  /// (the check's quadratic model is a step-start linearization, which those iterations replace).
  double end_elastic = 0.0;
  bool end_elastic_known = false;
  double residual = 0.0;      ///< relative Newton residual after the last iteration (iterations > 1)
};

}  // namespace quilt
