// The mode counts the per-vertex and per-element kernels are compiled for. At a fixed r the
// 3 × r, 12 × r and r × r products are unrolled and vectorised; Eigen's dynamic-size kernels
// reach a fraction of that at these sizes, and its GEMM (which it picks for any product with
// rows + cols + depth ≥ 20, fixed or not) spends more on packing than on the arithmetic.
#pragma once
#include <type_traits>

namespace quilt {

/// Calls f(std::integral_constant<int, r>) and returns true when r is one of the compiled
/// counts; returns false (the caller takes its dynamic-size path) otherwise.
template <class F>
bool with_fixed_modes(int r, F&& f) {
  switch (r) {
    case 10: f(std::integral_constant<int, 10>{}); return true;
    case 15: f(std::integral_constant<int, 15>{}); return true;
    case 20: f(std::integral_constant<int, 20>{}); return true;
    case 30: f(std::integral_constant<int, 30>{}); return true;
    case 40: f(std::integral_constant<int, 40>{}); return true;
    default: return false;
  }
}

}  // namespace quilt
