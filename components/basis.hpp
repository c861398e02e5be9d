// Basis: a domain's deformation modes U_i (DESIGN §2 "Basis"), baked, immutable, shared.
#pragma once
#include <memory>
#include <utility>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct BasisData {
  /// (3n_i × r) rows in the order of DomainInfo::vertices; UᵀMU = I and, for a free domain,
  /// Σ m_k U_k = 0 and Σ m_k X̂_k × U_k = 0 (mass-orthogonal to the six rigid modes).
  MatX U;
  /// Natural frequencies (Hz) of the reduced domain, eig(Uᵀ K_own U) over the domain's own
  /// elements at rest, ascending (what `quilt bake` reports).
  VecX frequencies_hz;
  /// Singular values of the mass-weighted pool, normalised by the first (how much the PCA
  /// dropped: sv[r] is the largest discarded one).
  VecX pool_singular_values;
};

/// Complete: every non-rigid motion of the domain (r = 3n_i − 6, or 3 × free vertices when
/// anchored), a check against full space on tiny meshes, never a method for real ones.
enum class BasisMethod { InterfaceAware, FreeInterface, Linear, Complete };
enum class BasisRegion { Whole, Neighbours };

struct BasisSettings {
  BasisMethod method = BasisMethod::InterfaceAware;
  BasisRegion region = BasisRegion::Whole;
  int modes = 20;          ///< r per domain                               [body] modes
  int linear_modes = 15;   ///< linear modes feeding the derivatives/PCA   [body.basis] linear_modes
  /// Free bodies: add the static responses to the six spin (centrifugal) loads m_k A x_k, A
  /// symmetric, to the pool (interface-aware and free-interface bases), so a spinning body
  /// stretches as the full mesh does about any axis. Off: the paper's modes and derivatives
  /// only. Pinned bodies never get them.                                 [body.basis] spin_modes
  bool spin_modes = true;
  std::vector<std::pair<int, int>> domain_modes;  ///< (domain, r) overrides
};

struct Basis {
  std::shared_ptr<const BasisData> data;
};

}  // namespace quilt
