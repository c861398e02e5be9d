// DomainForces: per-step reduced forces of one domain (deformation rows only), on the domain
// entity. Written by the fictitious-force and domain-elasticity stages, read by assembly.
#pragma once
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct DomainForces {
  VecX internal;     ///< (r) Uᵀ f(X̂ + Uq), elastic, local frame (generalized force)
  MatX stiffness;    ///< (r × r) Uᵀ K U (PSD-projected element stiffness)
  VecX fictitious;   ///< (r) Uᵀ f_fic (paper Eq. 3–4; Euler term only with inertia = paper)
  double energy = 0.0;  ///< elastic energy of the domain's own elements, J
  /// The same where `internal` and `stiffness` were evaluated: `energy` but for a full-space
  /// domain linearised at its predicted positions (FullSpaceGuess::Predicted).
  double linearised_energy = 0.0;
  int clamped_elements = 0;
  int inverted_elements = 0;
  // Scratch, sized once: x̃ = X̂ + Uq, the full-space force and stiffness of the domain's own
  // elements at x̃ (3n_i, in DomainInfo::vertices order), and K U.
  VecX local_positions;
  /// When every force of the domain comes from cubature rules, only the vertices those rules
  /// read (local indices, ascending) are kept current in local_positions; `local_all`: every
  /// vertex is. Rebuilt when the rules change (`local_needed_for`).
  std::vector<int> local_needed;
  bool local_all = true;
  const void* local_needed_for = nullptr;
  /// The domain rule's (∂vec(F)/∂q)ᵀ per rule element (r × 9 column-major, element after
  /// element): constant, since F is affine in q in the local frame. Built on the first step
  /// with a rule (`rule_dfdq_for` = the rule and the basis rows it came from).
  VecX rule_dfdq;
  const void* rule_dfdq_for[2] = {nullptr, nullptr};
  int rule_dfdq_modes = 0;  ///< the r it was built for
  VecX vertex_force;
  VecX start_positions;  ///< a predicted full-space domain's local positions at q (for `energy`)
  SparseMat vertex_stiffness;
  /// Exact evaluation: Kᵀ U row-major (3n × r; K read by its columns) and the r × r partial
  /// sums of Uᵀ(Kᵀ U) over kStiffnessChunks fixed row ranges, added in range order.
  RowMatX stiffness_basis;
  MatX stiffness_partials;
  /// A full-space domain (DomainInfo::full_space): the column of U holding each of its 3n
  /// dofs (−1: pinned) and U's entry there (1/√m), so Uᵀf and UᵀKU are read off f and the
  /// sparse K in O(nnz) instead of the dense products' O(n³).
  std::vector<int> dof_column;
  VecX dof_scale;
  /// A full-space domain's U^T K U (symmetrized) as values on vertex_stiffness's pattern, zero
  /// at pinned dofs; `stiffness` stays empty for it, since dense it would be (3n)² (the octopus's
  /// arm layer: 10 MB written, symmetrized and copied every step). `dof_transpose`: the value
  /// index of each entry's transpose.
  VecX dof_stiffness;
  std::vector<int> dof_transpose;
};

}  // namespace quilt
