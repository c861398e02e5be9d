// DomainForces: per-step reduced forces of one domain (deformation rows only), on the domain
// entity. Written by the fictitious-force and domain-elasticity stages, read by assembly.
#pragma once
#include <vector>

#include "engine/math/types.hpp"

namespace quilt {

struct DomainForces {
  VecX internal;     ///< (r) Uᵀ f(X̂ + Uq), elastic, local frame (generalized force)
  MatX stiffness;    ///< (r × r) Uᵀ K U (PSD-projected element stiffness)
  VecX fictitious;   ///< (r) Uᵀ f_fic (paper Eq. 3–4; Euler term only with inertia = paper)
  double energy = 0.0;  ///< elastic energy of the domain's own elements, J
  int clamped_elements = 0;
  int inverted_elements = 0;
  // Scratch, sized once: x̃ = X̂ + Uq (3n_i), and one accumulator per fixed chunk of elements
  // (summed in chunk order, so the result does not depend on the thread count).
  VecX local_positions;
  std::vector<VecX> chunk_force;
  std::vector<MatX> chunk_stiffness;
  std::vector<double> chunk_energy;
};

}  // namespace quilt
