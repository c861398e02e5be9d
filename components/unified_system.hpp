// UnifiedSystem: the one linear system of a body simulated in domains (DESIGN §2 "One-step
// backward Euler"): A Q' = b over every domain's Q = [q̇; v; ω], its factorization, and the
// per-group coupling accumulators. On the body entity; rebuilt every step, allocated once.
#pragma once
#include <cstdint>
#include <vector>

#include <Eigen/LU>

#include "quilt/components/cubature.hpp"
#include "quilt/engine/linalg/block_cholesky.hpp"
#include "quilt/engine/linalg/schur_cholesky.hpp"
#include "quilt/engine/linalg/sparse_cholesky.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

/// One CouplingGroup's terms at the current state: H = Gᵀ K G and f = Gᵀ f_e over the group's
/// elements (and springs), in the group's owner order; plus its scratch, sized once.
struct CouplingTerms {
  int group = 0;
  MatX stiffness;   ///< (dim × dim) H, without the h² factor
  /// `stiffness` holds its owner blocks on and above the owner diagonal only (H is symmetric
  /// there): the uniform rules write no lower blocks, and the assembly adds each upper block
  /// and its transpose. A lower block then holds nothing meaningful (see full_group_stiffness).
  bool upper = false;
  /// `stiffness` is not formed: the group's element stiffness is left summed per vertex pair
  /// (pair_stiffness), and the assembly projects it straight into the unified matrix, block by
  /// block of the matrix (project_deferred_coupling). Uniform rules at a compiled r only; asked
  /// for by evaluate_coupling's caller.
  bool deferred = false;
  MatX geometric;   ///< (dim × dim) −∂(Gᵀ)/∂s f (full tangent only; joined to H on steps that use it)
  VecX force;       ///< (dim)
  double energy = 0.0;
  double linearised_energy = 0.0;  ///< `energy` where `force` was evaluated
  /// Linearised at the predicted positions x + h v of its vertices (a full-space owner under
  /// FullSpaceGuess::Predicted), not at the step's state.
  bool predicted = false;
  int clamped_elements = 0;
  VecX positions;            ///< (3 n_g) world positions of the group's vertices
  VecX start_positions;      ///< (3 n_g) the same at the step's state, when `positions` are predicted
  VecX vertex_force;         ///< (3 n_g)
  VecX vertex_force_q;       ///< (3 n_g) non-uniform rules: the force the deformation rows see
  SparseMat vertex_stiffness;  ///< on the group mesh's pattern; groups with a full-space owner only (sized on first use)
  MatX G;                    ///< (3 n_g × dim) velocity map of the group's vertices; sized by the paths that fill it (empty for a group the rule kernels evaluate)
  /// Every element of the group at weight one: a group without a rule (exact forces) is
  /// evaluated through the uniform rule's kernels with it (set by init_coupling_terms).
  ElementRule whole;
  /// With a cubature rule: the group vertices its elements use (the only ones whose
  /// position and G are needed), and the rule they were gathered for.
  std::vector<int> rule_vertices;
  const void* rule_of_vertices = nullptr;
  /// Uniform rules: per rule vertex, (R U_k)ᵀ of its owner (r × 3 column-major, columns
  /// padded_modes(r) apart with zeros between, from rule_ru_offset[v]; −1 for vertices no rule element uses; stored transposed so the
  /// r-long columns vectorise) and its lever R x̃_k about the owner's centre (3 × n_g): the
  /// nonzero pieces of its row of G, without the dense 3 n_g × dim G.
  VecX rule_ru;
  std::vector<int> rule_ru_offset;
  Eigen::Matrix<double, 3, Eigen::Dynamic> lever;
  /// Uniform rules: the rule's weighted element stiffness summed per vertex pair (a, b), b's
  /// owner at or after a's, before it is projected, so each (row vertex, column owner) is
  /// projected once per step, not once per element touching it. Built with rule_vertices:
  /// pair_rows lists the rule vertices by owner slot; pairs [pair_begin[i·(S+1) + t],
  /// pair_begin[i·(S+1) + t + 1]) are row i's with column owner slot t (S owners); pair_col is
  /// each pair's column vertex; element_pairs holds each rule element's 16 pair indices
  /// (4a + b; −1 where b's owner precedes a's); pair_stiffness 9 values per pair.
  std::vector<int> pair_rows, pair_begin, pair_col, element_pairs;
  VecX pair_stiffness;
  /// Built with the pairs: owner slot s's rows are pair_rows[pair_slot_rows[s], pair_slot_rows[s + 1]),
  /// pair_counts[S·s + t] the pairs of row slot s and column slot t, and pairs_id a number no
  /// other pair list of the process has had (what the assembly's deferred plan is keyed by).
  std::vector<int> pair_slot_rows, pair_counts;
  std::uint64_t pairs_id = 0;
  /// A group with a full-space owner: H between full-space dofs as values on vertex_stiffness's
  /// pattern (the dense `stiffness` block there is left zero: it would be the domain's (3n)²),
  /// with each entry's row and column in the unified system (−1: not between two free
  /// full-space dofs) and the value index of its transpose. Built on the first evaluation.
  VecX full_stiffness;
  std::vector<int> full_row, full_col, full_transpose;
  /// The group's own free full-space dofs: their columns in the group vector and their rows in
  /// the unified system, ascending. Of a full-space owner's rows and columns of `stiffness`
  /// only these can be nonzero, so the blocks it shares with subspace owners are cleared,
  /// symmetrized and scattered through them alone.
  std::vector<int> full_dofs, full_dof_rows;
};

/// Where full-space dofs are linearised for a step (FullSpaceGuess::Predicted): a vertex at x
/// with velocity v is taken to x + δ, δ = h v + (Δ − I − h[ω]×)(x − c), Δ = exp(h[ω]×), with
/// (c, ω) the body's mean rigid motion: straight-line extrapolation but for its rigid turn,
/// which is exact (a straight line out of a fast spin stretches every tet: the free bar at
/// 10 rad/s with a layer failed its first step).
struct FullSpacePrediction {
  double h = 0.0;  ///< 0: no prediction (every force at the step's own state)
  Vec3 c = Vec3::Zero();
  Mat3 turn = Mat3::Zero();  ///< Δ − I − h[ω]×
  Vec3 offset(const Vec3& x, const Vec3& v) const { return h * v + turn * (x - c); }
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
  MatX newton_operator;  ///< (N × N) M̃ + hD̃ of the step, for Newton iterations past the first (sized on first use)
  VecX scratch_rhs, scratch_x;  ///< (N) per-body scratch of the contact solve (sized once, reused)
  VecX external_before, force_before, external_solved, force_solved;  ///< (N) the contact passes' copies
  BlockCholesky block;
  /// Domain pairs (i, j) whose block of A may be nonzero, both orders and the diagonal: the
  /// dense N × N passes of the assembly visit only these (armadillo_101k's 11 domains: 61 of
  /// 121 blocks). A pair with a full-space domain is not here but in `sparse_runs`. Until
  /// analyze_unified_system (`pattern_known`), every entry.
  std::vector<std::pair<int, int>> blocks;
  bool pattern_known = false;
  /// In a full-space domain's rows and columns A is as sparse as the mesh: the entries that may
  /// be nonzero there, as runs of consecutive rows in one column (a vertex's three dofs, or a
  /// subspace domain's rows), so the N × N passes stay O(nnz).
  struct ColumnRun {
    int col = 0, row = 0, count = 0;
  };
  std::vector<ColumnRun> sparse_runs;
  /// The deferred coupling groups (CouplingTerms::deferred) by where they land: per upper block
  /// of the matrix, its (group, owner slot a, owner slot b) in group order,
  /// [deferred_begin[k], deferred_begin[k + 1]) for deferred_blocks[k]; deferred_order the
  /// blocks by falling vertex-pair count, deferred_pairs their total. Made again only when
  /// deferred_key (per group its pairs_id, 0 where not deferred) changes.
  struct DeferredSource {
    int group = 0, a = 0, b = 0;
  };
  std::vector<std::pair<int, int>> deferred_blocks;
  std::vector<int> deferred_begin;
  std::vector<DeferredSource> deferred_sources;
  std::vector<int> deferred_order;
  std::size_t deferred_pairs = 0;
  std::vector<std::uint64_t> deferred_key;
  SparseCholesky sparse{SparseBackend::Cholmod};
  SparseMat A_sparse;                  ///< block-sparse copy for the CHOLMOD comparison
  SchurCholesky schur;                 ///< ReducedSolver::Schur (full-space domains eliminated first)
  Eigen::PartialPivLU<MatX> lu;
  std::vector<CouplingTerms> coupling;  ///< one per CouplingGroup
  VecX external;  ///< (N) generalized gravity and user forces (for the energy check's work)
  VecX explicit_force;  ///< (N) fictitious and gyroscopic terms, frozen at the step start
  /// (N × N, block diagonal) ∂(fictitious and gyroscopic)/∂Q at the step start (full tangent:
  /// A = M̃ + h(D̃ − J) + h²K̃, b = M̃Q + hF − hJQ); empty otherwise.
  MatX fictitious_jacobian;
  /// (N × N, block diagonal) −∂(fictitious and gyroscopic)/∂s, their change with the domains'
  /// shape and orientation (full tangent; in A's h² term beside `stiffness`); empty otherwise.
  MatX inertial_stiffness;
  /// (N × N) the part of `stiffness` from world-fixed forces (contact springs and the geometric
  /// terms of contact and user forces): linearised at the step start, not at the prediction.
  MatX external_stiffness;
  /// This step's linearisation about the body's predicted rigid motion (assemble_predicted):
  /// the rigid motion's velocities Q̃, the elastic force T(F − F_ext − F_explicit) and stiffness
  /// T(K̃ − K̃_ext)Tᵀ there, for the energy check's model of the step.
  bool predicted = false;
  /// This step uses the full tangent (the model asks for it and the step has no contacts: a
  /// contact step keeps the paper's start-linearised symmetric terms, measured in the note of
  /// systems/step/unified_assembly.cpp). Set when the step's explicit terms are evaluated.
  bool full_step = false;
  VecX predicted_velocity, predicted_force;
  MatX predicted_stiffness;
  double start_energy = 0.0;  ///< kinetic (exact mass) + elastic at the step start, J
  double start_elastic = 0.0; ///< elastic at the step start, J
  /// Full-space domains and their groups linearised at predicted positions x̃ = x + δ (the "P"
  /// part of the elastic terms; the others at the step's state): the elastic energy where each
  /// part was evaluated, J, and Gᵀ K_P δ (N), f_P·δ and δ·K_P δ, which the step's right side and
  /// its quadratic energy model need (when prediction.h != 0).
  double linearised_elastic = 0.0;
  VecX part_kd;
  double part_fd = 0.0, part_dkd = 0.0;
  /// This step's linearisation point of its full-space domains, set by domain_elasticity and
  /// read by the coupling, the assembly and the solve's fallback.
  FullSpacePrediction prediction;
  double peak_energy = 0.0;   ///< largest start_energy seen, J
  /// The energy the run started from, J: start_energy of the first step after load, set_state
  /// or restore (negative until then). With work_done it bounds the kinetic energy for good: a
  /// slow blow-up raises peak_energy with it, never this.
  double reference_energy = -1.0;
  double work_done = 0.0;     ///< external work since the reference, over the steps that passed the check, J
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
  /// ‖r‖/‖r(0)‖ after each iteration of the last step (the first: the one-step solve), for
  /// convergence checks; capacity kept across steps.
  std::vector<double> newton_residuals;
};

}  // namespace quilt
