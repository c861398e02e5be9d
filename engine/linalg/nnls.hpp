// Non-negative least squares, min ‖A x − b‖₂ subject to x ≥ 0, by the Lawson–Hanson active-set
// method. Cubature optimisation (An, Kim & James 2008) fits non-negative quadrature weights with
// it; negative weights would make the reduced energy indefinite. It is written here rather than
// taken from a library because the method depends on its termination and degeneracy handling
// (dual tolerance, rejection of dependent or wrong-signed entering columns), which we want to
// control and test.
#pragma once
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct NnlsResult {
  VecX x;                 ///< ≥ 0, length A.cols()
  double residual = 0;    ///< ‖A x − b‖₂, evaluated on the original A and b
  int iterations = 0;     ///< outer (active-set) iterations: columns moved into the passive set
  bool converged = false; ///< false only when the iteration cap stopped the solve early
  double tolerance = 0;   ///< the dual tolerance actually used (the default is computed)
};

/// min ‖A x − b‖₂ subject to x ≥ 0, Lawson & Hanson (1974) active-set algorithm (NNLS, ch. 23),
/// with a tolerance on the dual (gradient) for termination and an iteration cap (default 3·cols).
///
/// On return with converged = true the KKT conditions hold for g = Aᵀ(b − A x): g_i ≤ tolerance
/// where x_i = 0 and g_i ≈ 0 (round-off) where x_i > 0, except that a column numerically dependent
/// on the passive ones, or whose entry would come out non-positive, is not entered (as in the
/// original algorithm; in exact arithmetic that cannot happen for g_i > 0). A is dense, any shape
/// (over- or underdetermined, rank deficient). tolerance < 0 selects
/// 10·ε·max(m, n)·max_j‖a_j‖·‖b‖, i.e. round-off level of g. max_iterations < 0 selects 3·cols; on
/// hitting the cap the current feasible iterate is returned with converged = false.
NnlsResult solve_nnls(const MatX& A, const VecX& b, int max_iterations = -1, double tolerance = -1);

}  // namespace quilt
