// Modal analysis of a whole mesh: K φ = λ M φ at rest (lumped M), free or with pinned
// vertices removed, by Spectra's shift-invert Lanczos. Frequencies f = √λ / 2π in Hz.
#pragma once
#include <vector>

#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"

namespace quilt {

struct ModalResult {
  VecX eigenvalues;           ///< λ (rad²/s²), ascending, rigid modes removed when free
  MatX modes;                 ///< (3n × count) M-orthonormal, zero rows at pinned vertices
  VecX rigid_eigenvalues;     ///< the six dropped λ of a free body (empty when pinned)
  std::vector<double> frequencies_hz() const;
};

/// The `count` lowest non-rigid modes. `pinned` has one flag per vertex (empty: free body).
/// A free body's six lowest eigenvalues are dropped as rigid modes; a warning is added when
/// they are not small next to the first elastic one (|λ_rigid| > 1e-6 λ₁).
Result<ModalResult> compute_modes(const FemAssembly& fem, const VecX& vertex_mass,
                                  const std::vector<char>& pinned, int count, Warnings& warnings);

}  // namespace quilt
