// Static equilibrium f(x) + f_ext = 0 with pinned vertices held: load stepping, and at each
// load level Newton on Π(x) = Ψ(x) − f_extᵀx with the PSD-projected stiffness and an Armijo
// backtracking line search (so each step decreases Π even where the element is inverted).
#pragma once
#include "quilt/components/pins.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/linalg/sparse_cholesky.hpp"

namespace quilt {

struct StaticSettings {
  int load_steps = 1;           ///< external load applied in this many equal increments
  int max_iterations = 50;      ///< Newton iterations per load step
  double tolerance = 1e-8;      ///< ‖g_free‖ ≤ tolerance · ‖f_ext,free‖
  SparseBackend backend = SparseBackend::Auto;
};

struct StaticResult {
  VecX x;                       ///< (3n) equilibrium positions, m
  int iterations = 0;           ///< Newton iterations over all load steps
  double residual = 0.0;        ///< final relative residual
};

/// Starts from the rest positions with pinned vertices at their targets.
Result<StaticResult> solve_static(const FemAssembly& fem, const Pins& pins, const VecX& f_ext,
                                  const StaticSettings& settings);

}  // namespace quilt
