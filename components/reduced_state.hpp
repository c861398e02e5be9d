// ReducedState: a domain's reduced deformation coordinates q and their rate q̇ (r each), on
// the domain entity. Units: q is in √kg·m because the basis is mass-orthonormal (UᵀMU = I).
#pragma once
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct ReducedState {
  VecX q;   ///< (r)
  VecX qd;  ///< (r) q̇
};

}  // namespace quilt
