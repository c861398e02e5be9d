// Bake stage: greedy cubature point selection (An, Kim & James 2008, §4). Reduced internal forces
// are integrated as Σ_e w_e f_e(q) over a few sampled elements instead of over the whole mesh;
// the elements and their non-negative weights are fitted so that the sum reproduces the exact
// integral on training poses. Non-negative weights keep every sampled element's energy counted
// with its own sign, so the reduced energy stays a sum of element energies.
#pragma once
#include <cstdint>
#include <functional>
#include <utility>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct CubatureSettings {
  double tolerance = 0.01;        ///< stop when ‖A_S w − b‖ / ‖b‖ ≤ tolerance
  int max_samples = 200;          ///< sample (element) budget
  int min_samples = 0;            ///< keep selecting past the tolerance up to this many (≤ max_samples)
  int candidates = 100;           ///< random subset size scored per iteration (An et al. §4.3: |C|)
  int samples_per_iteration = 1;  ///< elements added per greedy iteration (the best-scoring ones)
  std::uint64_t seed = 1;         ///< same seed, same result
  int max_iterations = 0;  ///< iteration cap, a safety net; ≤ 0: 10·min(max_samples, count) + 10
};

struct CubatureResult {
  std::vector<int> elements;   ///< selected element ids, in selection order
  VecX weights;                ///< ≥ 0, one per selected element
  double relative_error = 0;   ///< final ‖A_S w − b‖ / ‖b‖ on the training data
  std::vector<std::pair<int, double>> history;  ///< (sample count, relative error) after each NNLS
  int iterations = 0;          ///< greedy iterations run
  int column_evaluations = 0;  ///< calls of `column`
};

/// Greedy cubature: `column(e, out)` writes element e's contribution (length b.size()) to the
/// stacked training target, so that Σ_e column(e) = b for the exact integral (weights all 1);
/// `out` is zeroed before each call. Each iteration: residual r = b − A_S w; score a random subset
/// of `candidates` unselected elements by the normalized correlation (column·r)/‖column‖; add the
/// best `samples_per_iteration`; re-solve NNLS on all selected columns (non-negative weights);
/// prune elements whose weight became zero. Stop at tolerance or max_samples. Columns of selected
/// elements are computed once and kept. Deterministic for a seed.
///
/// Refinements of the paper's loop: only scores above round-off count as improving, and when a
/// whole subset has none, further random subsets of the remaining elements are scored before
/// giving up (so the selection also stops when no element can reduce the residual); weights
/// whose contribution w·‖column‖ is at round-off level of the fit are pruned like zero ones;
/// elements that were added and immediately pruned are not scored again until the residual
/// changes. An empty or zero b gives an empty selection with relative error 0.
CubatureResult optimize_cubature(const std::function<void(int, Eigen::Ref<VecX>)>& column,
                                 int element_count, const VecX& b,
                                 const CubatureSettings& settings);

}  // namespace quilt
