// FullSpaceWorkspace: matrices, factorization and counters reused by the full-space solver
// across steps (nothing is allocated per step once the pattern exists).
#pragma once
#include <vector>

#include "quilt/engine/linalg/sparse_cholesky.hpp"

namespace quilt {

struct FullSpaceWorkspace {
  SparseMat K;            ///< stiffness at the current iterate (fem pattern)
  SparseMat K_damping;    ///< stiffness at the step start, for Rayleigh βK
  SparseMat A;            ///< Newton matrix M + hD + h²K with pinned rows/cols = identity
  SparseCholesky solver;
  std::vector<int> pinned_values;  ///< value indices of A in a pinned row or column
  std::vector<int> diagonal;       ///< (3n) value index of A(i,i)
  VecX force, gradient, dx, x_trial;
  VecX x, y, scratch;  ///< Newton iterate, inertial target x + h v, x − x₀
  // Statistics of the last step.
  int newton_iterations = 0;
  double residual = 0.0;           ///< final relative residual
  int clamped_elements = 0;
  int inverted_elements = 0;
};

}  // namespace quilt
