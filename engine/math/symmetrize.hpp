// symmetrize(A): A ← (A + Aᵀ)/2 in place. `A = 0.5 * (A + A.transpose()).eval()` gives the same
// bits (a + b = b + a, and (a + a)/2 = a) but allocates a temporary on every call.
#pragma once
#include "quilt/engine/math/types.hpp"

namespace quilt {

inline void symmetrize(MatX& A) {
  const Eigen::Index n = A.rows();
  for (Eigen::Index j = 0; j < n; ++j)
    for (Eigen::Index i = 0; i < j; ++i) {
      const double m = 0.5 * (A(i, j) + A(j, i));
      A(i, j) = m;
      A(j, i) = m;
    }
}

}  // namespace quilt
