// Greedy cubature selection. The training target b is long (reduced dimension × training poses)
// while the selection stays small, so the NNLS is not solved on the tall matrix A_S itself: the
// selected columns are kept in an incrementally built Householder basis, A_S = Q [R; 0], and the
// NNLS runs on the small system (R, Q₁ᵀb), which has the same objective up to the constant
// ‖Q₂ᵀb‖ and the same gradients. Adding a column then costs O(m·k) instead of refactoring
// O(m·k²) every iteration. The residual that drives the scoring is still formed from the kept
// columns themselves, so the reported error does not depend on the compression.
#include "systems/bake/cubature_optimization.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <random>

#include "quilt/engine/error.hpp"
#include "quilt/engine/linalg/nnls.hpp"

namespace quilt {

namespace {

// Uniform integer in [0, bound) by rejection on mt19937_64's raw output, which the standard fixes
// bit for bit; std::uniform_int_distribution's mapping is left to the library.
class Random {
 public:
  explicit Random(std::uint64_t seed) : engine_(seed) {}
  std::uint64_t below(std::uint64_t bound) {
    const std::uint64_t threshold = (0 - bound) % bound;  // 2⁶⁴ mod bound
    for (;;) {
      const std::uint64_t x = engine_();
      if (x >= threshold) return x % bound;
    }
  }

 private:
  std::mt19937_64 engine_;
};

// Columns of A_S in the orthogonal basis of their own QR factorization. Reflector j acts on rows
// j..m-1. A pruned column is simply dropped: the others keep their coordinates, so the small
// system stays exact, with one surplus row per pruned column until rebuild().
class CompressedColumns {
 public:
  explicit CompressedColumns(const VecX& b) : b_(b), c_(b) {}

  void append(const VecX& a) {
    const int m = int(b_.size());
    VecX y = a;
    for (int j = 0; j < reflectors(); ++j) reflect(j, y);
    const int k = reflectors();
    if (k < m) {
      const auto tail = y.tail(m - k);
      const double sigma = tail.norm();
      if (sigma > 0) {  // otherwise the column already lies in the span of the basis
        const double u0 = tail(0);
        const double alpha = u0 > 0 ? -sigma : sigma;
        VecX v = tail;
        v(0) -= alpha;
        v_.push_back(std::move(v));
        beta_.push_back(1.0 / (sigma * (sigma + std::abs(u0))));
        reflect(k, c_);
        y(k) = alpha;
      }
    }
    cols_.push_back(y.head(reflectors()));
  }

  void remove(int i) { cols_.erase(cols_.begin() + i); }
  int size() const { return int(cols_.size()); }
  int reflectors() const { return int(v_.size()); }

  /// Refactors from the given columns (the ones still selected), dropping surplus rows.
  void rebuild(const std::vector<VecX>& columns) {
    v_.clear();
    beta_.clear();
    cols_.clear();
    c_ = b_;
    for (const VecX& a : columns) append(a);
  }

  MatX matrix() const {
    MatX R = MatX::Zero(reflectors(), size());
    for (int i = 0; i < size(); ++i) R.col(i).head(cols_[i].size()) = cols_[i];
    return R;
  }
  VecX rhs() const { return c_.head(reflectors()); }

 private:
  void reflect(int j, VecX& y) const {
    const VecX& v = v_[j];
    auto seg = y.tail(v.size());
    seg -= (beta_[j] * v.dot(seg)) * v;
  }

  VecX b_;
  VecX c_;                   // Qᵀ b
  std::vector<VecX> v_;      // Householder vectors, v_[j] of length m − j
  std::vector<double> beta_;
  std::vector<VecX> cols_;   // Qᵀ a_i, truncated below its last nonzero row
};

struct Pick {
  double score = 0;
  int element = -1;
  VecX column;
};

}  // namespace

CubatureResult optimize_cubature(const std::function<void(int, Eigen::Ref<VecX>)>& column,
                                 int element_count, const VecX& b,
                                 const CubatureSettings& settings) {
  QUILT_ASSERT(element_count >= 0, "optimize_cubature: negative element count");
  QUILT_ASSERT(settings.candidates >= 1, "optimize_cubature: candidates must be at least 1");
  QUILT_ASSERT(settings.samples_per_iteration >= 1,
               "optimize_cubature: samples_per_iteration must be at least 1");
  QUILT_ASSERT(b.allFinite(), "optimize_cubature: non-finite target");

  CubatureResult out;
  out.weights.resize(0);
  const int m = int(b.size());
  const double b_norm = b.norm();
  if (!(b_norm > 0)) return out;  // nothing to integrate: the empty rule is exact

  const int budget = std::clamp(settings.max_samples, 0, element_count);
  const std::size_t per_iteration = std::size_t(std::max(1, settings.samples_per_iteration));
  const std::size_t candidates = std::size_t(std::max(1, settings.candidates));
  const std::int64_t max_iterations = settings.max_iterations > 0
                                          ? std::int64_t(settings.max_iterations)
                                          : 10 * std::int64_t(budget) + 10;

  // pool = unselected elements; where[e] = e's index in pool, −1 while selected.
  const auto n = std::size_t(element_count);
  std::vector<int> pool(n), where(n);
  std::iota(pool.begin(), pool.end(), 0);
  std::iota(where.begin(), where.end(), 0);
  auto swap_in_pool = [&](std::size_t i, std::size_t j) {
    std::swap(pool[i], pool[j]);
    where[pool[i]] = int(i);
    where[pool[j]] = int(j);
  };
  auto take_from_pool = [&](int e) {
    const std::size_t i = std::size_t(where[e]);
    swap_in_pool(i, pool.size() - 1);
    pool.pop_back();
    where[e] = -1;
  };
  auto return_to_pool = [&](int e) {
    where[e] = int(pool.size());
    pool.push_back(e);
  };
  // Elements added and pruned at once are not rescored against the same residual (they would be
  // picked again and the loop would stall); cleared when the residual changes.
  std::vector<char> rejected(n, 0);
  std::vector<int> rejected_list;

  std::vector<VecX> columns;  // kept columns of the selected elements
  std::vector<double> column_norms;
  CompressedColumns compressed(b);
  VecX weights(0);
  VecX r = b;
  VecX scratch(m);
  Random rng(settings.seed);
  double error = 1;
  constexpr double kEps = std::numeric_limits<double>::epsilon();

  const int minimum = std::min(settings.min_samples, budget);
  while ((error > settings.tolerance || int(out.elements.size()) < minimum) && int(out.elements.size()) < budget &&
         out.iterations < max_iterations) {
    ++out.iterations;
    const std::size_t want =
        std::min(per_iteration, std::size_t(budget) - out.elements.size());

    // Scores below the round-off of r itself cannot be trusted to point downhill.
    double magnitude = b_norm;
    for (std::size_t i = 0; i < columns.size(); ++i) magnitude += weights(int(i)) * column_norms[i];
    const double noise = 64 * kEps * magnitude;

    // Score random subsets (partial Fisher–Yates over the pool) until one holds an element that
    // correlates positively with the residual.
    std::vector<Pick> best;  // descending score, at most `want`
    std::size_t drawn = 0;
    while (drawn < pool.size() && best.empty()) {
      const std::size_t end = std::min(pool.size(), drawn + candidates);
      for (; drawn < end; ++drawn) {
        swap_in_pool(drawn, drawn + std::size_t(rng.below(pool.size() - drawn)));
        const int e = pool[drawn];
        if (rejected[e]) continue;
        scratch.setZero();
        column(e, scratch);
        ++out.column_evaluations;
        const double norm = scratch.norm();
        if (!(norm > 0) || !std::isfinite(norm)) continue;
        const double score = scratch.dot(r) / norm;
        if (!(score > noise)) continue;
        if (best.size() == want && !(score > best.back().score)) continue;
        auto at = std::find_if(best.begin(), best.end(),
                               [&](const Pick& p) { return score > p.score; });
        at = best.insert(at, Pick{score, e, scratch});
        if (best.size() > want) best.pop_back();
      }
    }
    if (best.empty()) break;  // no unselected element can reduce the residual

    const std::size_t first_new = out.elements.size();
    for (Pick& p : best) {
      take_from_pool(p.element);
      out.elements.push_back(p.element);
      compressed.append(p.column);
      column_norms.push_back(p.column.norm());
      columns.push_back(std::move(p.column));
    }

    const NnlsResult nnls = solve_nnls(compressed.matrix(), compressed.rhs());

    // Prune zero weights, keeping selection order. Where the exact optimum puts a column on the
    // boundary (its weight is exactly zero, e.g. b is fitted without it), the active-set solve
    // can leave it at a round-off-sized positive weight instead; such a sample only costs
    // evaluation time, so contributions below round-off of the fitted sum count as zero too.
    double fitted = b_norm;
    for (std::size_t i = 0; i < out.elements.size(); ++i)
      fitted += nnls.x(int(i)) * column_norms[i];
    const double negligible = 64 * kEps * fitted;
    bool new_survived = false;
    std::size_t kept = 0;
    std::vector<double> kept_weights;
    const std::size_t count = out.elements.size();
    for (std::size_t i = 0; i < count; ++i) {
      const int e = out.elements[i];
      const double w = nnls.x(int(i));
      if (w > 0 && w * column_norms[i] > negligible) {
        if (i >= first_new) new_survived = true;
        if (kept != i) {
          out.elements[kept] = e;
          columns[kept] = std::move(columns[i]);
          column_norms[kept] = column_norms[i];
        }
        kept_weights.push_back(w);
        ++kept;
      } else {
        compressed.remove(int(kept));  // its slot: the kept ones before it
        return_to_pool(e);
        if (i >= first_new) {
          rejected[e] = 1;
          rejected_list.push_back(e);
        }
      }
    }
    out.elements.resize(kept);
    columns.resize(kept);
    column_norms.resize(kept);
    weights = Eigen::Map<const VecX>(kept_weights.data(), Eigen::Index(kept));
    if (compressed.reflectors() > compressed.size() + std::max(16, compressed.size() / 2))
      compressed.rebuild(columns);

    r = b;
    for (std::size_t i = 0; i < kept; ++i) r -= weights(int(i)) * columns[i];
    error = r.norm() / b_norm;
    out.history.emplace_back(int(kept), error);

    if (new_survived) {
      for (int e : rejected_list) rejected[e] = 0;
      rejected_list.clear();
    }
  }

  out.weights = weights;
  out.relative_error = error;
  return out;
}

}  // namespace quilt
