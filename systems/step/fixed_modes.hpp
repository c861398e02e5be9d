// The mode counts the per-vertex and per-element kernels are compiled for. At a fixed r the
// 3 × r, 12 × r and r × r products are unrolled and vectorised; Eigen's dynamic-size kernels
// reach a fraction of that at these sizes, and its GEMM (which it picks for any product with
// rows + cols + depth ≥ 20, fixed or not) spends more on packing than on the arithmetic.
#pragma once
#include <iterator>
#include <type_traits>
#include <utility>

namespace quilt {

/// The compiled counts, rising: with_fixed_modes instantiates each.
inline constexpr int kFixedModeCounts[] = {10, 15, 20, 30, 40};

/// The smallest compiled count at or above r (0 for r ≤ 0; r itself above the largest).
constexpr int fixed_modes_ceiling(int r) {
  if (r <= 0) return 0;
  for (int c : kFixedModeCounts)
    if (r <= c) return c;
  return r;
}

/// Calls f(std::integral_constant<int, r>) and returns true when r is one of the compiled
/// counts; returns false (the caller takes its dynamic-size path) otherwise.
template <class F, std::size_t... I>
bool with_fixed_modes_impl(int r, F& f, std::index_sequence<I...>) {
  return ((r == kFixedModeCounts[I] ? (f(std::integral_constant<int, kFixedModeCounts[I]>{}), true) : false) || ...);
}
template <class F>
bool with_fixed_modes(int r, F&& f) {
  return with_fixed_modes_impl(r, f, std::make_index_sequence<std::size(kFixedModeCounts)>{});
}

/// Rows the rule kernels keep r-long columns in: 30 → 32 (zeros below). armadillo_101k 11 × 30
/// (-march=native, 2 threads): 5.43 ms/step unpadded, the domain and coupling kernels at 19 and
/// 28 GFLOP/s against 44 and 72 at r = 40 (the 2 odd rows of each column in scalar code); 3.8–4.1
/// padded. Padding 20 → 24 measured slower (2.24–2.35 against 1.91–1.97 ms): 20 rows are two
/// 8-wide vectors and a 4-wide one, and the 20% more arithmetic costs more than it saves.
/// 15 → 16: the hammock as one domain at 15 modes, the domain stage 0.039 ms unpadded (8
/// GFLOP/s), 0.010 padded (33), the step 0.104 → 0.076 ms.
constexpr int padded_modes(int r) { return r == 30 ? 32 : r == 15 ? 16 : r; }

}  // namespace quilt
