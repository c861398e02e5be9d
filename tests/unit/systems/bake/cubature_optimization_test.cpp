// optimize_cubature checks on synthetic column sets, where the exact answer is known: a full
// budget reproduces b = Σ columns, a planted two-element rule is recovered with its weights
// (and without recomputing selected columns), candidates are ranked by direction rather than
// length, the error history never increases, the run is a pure function of the seed, the
// sample budget is a hard cap, and a 1-D moment-fitting problem (a quadrature rule in disguise)
// is solved with few samples.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "systems/bake/cubature_optimization.hpp"

#include "quilt/engine/linalg/nnls.hpp"

namespace quilt {
namespace {

/// Standard normal entries by Box–Muller on mt19937_64's raw output, so the data (and the
/// counts some tests assert, such as how many samples get pruned) are the same under every
/// standard library; std::normal_distribution is not.
MatX random_columns(int rows, int cols, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto uniform = [&] { return (double(rng() >> 11) + 0.5) * 0x1.0p-53; };  // (0, 1)
  MatX A(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i)
      A(i, j) = std::sqrt(-2 * std::log(uniform())) * std::cos(6.283185307179586 * uniform());
  return A;
}

/// Columns with a common positive trend plus noise, like element force contributions that all
/// carry part of the same deformation; b = Σ columns then has many good sparse approximations.
MatX trend_columns(int rows, int cols, std::uint64_t seed) {
  MatX A = 0.3 * random_columns(rows, cols, seed);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) A(i, j) += 1.0 + std::sin(0.1 * i * (1 + j % 7));
  return A;
}

auto columns_of(const MatX& A) {
  return [&A](int e, Eigen::Ref<VecX> out) { out += A.col(e); };  // relies on out being zeroed
}

double direct_error(const MatX& A, const VecX& b, const CubatureResult& r) {
  VecX s = VecX::Zero(b.size());
  for (std::size_t i = 0; i < r.elements.size(); ++i) s += r.weights(int(i)) * A.col(r.elements[i]);
  return (s - b).norm() / b.norm();
}

void expect_valid(const MatX& A, const VecX& b, const CubatureResult& r, int max_samples) {
  ASSERT_EQ(r.weights.size(), Eigen::Index(r.elements.size()));
  EXPECT_LE(int(r.elements.size()), max_samples);
  std::set<int> unique(r.elements.begin(), r.elements.end());
  EXPECT_EQ(unique.size(), r.elements.size());
  for (int e : r.elements) {
    EXPECT_GE(e, 0);
    EXPECT_LT(e, A.cols());
  }
  if (r.weights.size() > 0) {
    EXPECT_GT(r.weights.minCoeff(), 0.0);  // zero weights are pruned
  }
  EXPECT_NEAR(r.relative_error, direct_error(A, b, r), 1e-12);
  ASSERT_FALSE(r.history.empty());
  EXPECT_EQ(r.history.back().first, int(r.elements.size()));
  EXPECT_EQ(r.history.back().second, r.relative_error);
}

/// The weights are the NNLS optimum on the selected columns (the selection runs its NNLS on a
/// compressed system; this solves on the columns themselves).
void expect_nnls_optimal(const MatX& A, const VecX& b, const CubatureResult& r) {
  MatX As(A.rows(), Eigen::Index(r.elements.size()));
  for (std::size_t i = 0; i < r.elements.size(); ++i) As.col(int(i)) = A.col(r.elements[i]);
  const NnlsResult direct = solve_nnls(As, b);
  ASSERT_TRUE(direct.converged);
  EXPECT_LE((direct.x - r.weights).lpNorm<Eigen::Infinity>(), 1e-9 * (1 + direct.x.norm()));
}

TEST(CubatureOptimization, FullBudgetReproducesExactIntegral) {
  for (const auto& [rows, cols] : {std::pair{60, 20}, std::pair{10, 30}}) {
    const MatX A = random_columns(rows, cols, 3);
    const VecX b = A.rowwise().sum();
    CubatureSettings s;
    s.tolerance = 0;
    s.max_samples = cols;
    s.candidates = 8;
    const CubatureResult r = optimize_cubature(columns_of(A), cols, b, s);
    expect_valid(A, b, r, cols);
    EXPECT_LE(r.relative_error, 1e-10) << rows << "x" << cols;
    if (rows > cols) {  // independent columns: the only exact non-negative rule is all ones
      ASSERT_EQ(int(r.elements.size()), cols);
      for (int i = 0; i < cols; ++i) EXPECT_NEAR(r.weights(i), 1.0, 1e-10);
    }
  }
}

TEST(CubatureOptimization, RecoversPlantedTwoElementRule) {
  MatX A = random_columns(100, 30, 5);
  const VecX b = 3.0 * A.col(5) + 2.0 * A.col(11);
  for (int per : {1, 2}) {
    CubatureSettings s;
    s.tolerance = 1e-12;
    s.candidates = 30;  // score every element, so the planted ones are always seen
    s.samples_per_iteration = per;
    int calls = 0;
    auto counted = [&](int e, Eigen::Ref<VecX> out) {
      ++calls;
      out = A.col(e);
    };
    const CubatureResult r = optimize_cubature(counted, 30, b, s);
    expect_valid(A, b, r, s.max_samples);
    ASSERT_EQ(r.elements.size(), 2u) << per;
    // Selected columns are kept, never recomputed: one pass over all 30, then (one at a time)
    // a second pass over the 29 still unselected.
    EXPECT_EQ(r.column_evaluations, calls);
    EXPECT_EQ(calls, per == 1 ? 30 + 29 : 30);
    std::map<int, double> w;
    for (int i = 0; i < 2; ++i) w[r.elements[std::size_t(i)]] = r.weights(i);
    ASSERT_EQ(w.count(5), 1u);
    ASSERT_EQ(w.count(11), 1u);
    EXPECT_NEAR(w[5], 3.0, 1e-10);
    EXPECT_NEAR(w[11], 2.0, 1e-10);
    EXPECT_LE(r.relative_error, 1e-12);
  }
  // With tolerance 0 the exact fit is followed by one scan that finds only round-off-sized
  // scores and stops, instead of adding noise-correlated elements for NNLS to reject.
  CubatureSettings s;
  s.tolerance = 0;
  s.candidates = 30;
  const CubatureResult r = optimize_cubature(columns_of(A), 30, b, s);
  EXPECT_EQ(r.elements.size(), 2u);
  EXPECT_EQ(r.iterations, 3);
  EXPECT_EQ(r.column_evaluations, 30 + 29 + 28);
}

TEST(CubatureOptimization, ScoresByNormalizedCorrelation) {
  // Element 0 is b itself; element 1 is long but mostly orthogonal to b, so its raw dot product
  // with the residual is 30× larger while its direction is much worse. Elements 2.. are noise.
  const int m = 40, n = 12;
  MatX A = 0.01 * random_columns(m, n, 21);
  VecX u = VecX::Zero(m), v = VecX::Zero(m);
  u(0) = 1;
  v(1) = 1;
  A.col(0) = u;
  A.col(1) = 100 * (0.3 * u + 0.95 * v);
  const VecX b = u;
  CubatureSettings s;
  s.tolerance = 1e-12;
  s.max_samples = 1;
  s.candidates = n;
  const CubatureResult r = optimize_cubature(columns_of(A), n, b, s);
  ASSERT_EQ(r.elements, std::vector<int>{0});
  EXPECT_NEAR(r.weights(0), 1.0, 1e-14);
  EXPECT_LE(r.relative_error, 1e-14);
}

TEST(CubatureOptimization, ErrorHistoryIsNonIncreasing) {
  const MatX A = trend_columns(80, 400, 7);
  const VecX b = A.rowwise().sum();
  for (int per : {1, 3}) {
    CubatureSettings s;
    s.tolerance = 0;
    s.max_samples = 40;
    s.candidates = 25;
    s.samples_per_iteration = per;
    const CubatureResult r = optimize_cubature(columns_of(A), 400, b, s);
    expect_valid(A, b, r, 40);
    expect_nnls_optimal(A, b, r);
    EXPECT_EQ(int(r.history.size()), r.iterations);
    for (std::size_t i = 1; i < r.history.size(); ++i)
      EXPECT_LE(r.history[i].second, r.history[i - 1].second * (1 + 1e-12) + 1e-15) << i;
    EXPECT_LT(r.relative_error, r.history.front().second);
    EXPECT_LT(r.relative_error, 0.1);
  }
}

TEST(CubatureOptimization, PrunesDecoysAndKeepsWeightsOptimal) {
  // b = e0 + e1 + 0.05·Σ g_k. Decoys 0.7(e0 + e1) + 0.3 e_j correlate better with b than the
  // true elements e0, e1, so the first batch of 40 takes all 38 of them, but b is fitted exactly
  // without them, so NNLS zeroes and prunes every decoy. The g_k live on coordinates the decoys
  // do not touch; the second batch takes them along with random fillers, which are pruned in
  // turn. So many prunes make the compressed system refactor before the second NNLS.
  const int m = 200, decoys = 38, g = 10, fillers = 100;
  const int n = 2 + decoys + g + fillers;
  MatX A = MatX::Zero(m, n);
  A(0, 0) = 1;
  A(1, 1) = 1;
  for (int j = 0; j < decoys; ++j) {
    A(0, 2 + j) = A(1, 2 + j) = 0.7;
    A(2 + j, 2 + j) = 0.3;
  }
  const int first_g = 2 + decoys;
  A.block(2 + decoys, first_g, m - 2 - decoys, g) = random_columns(m - 2 - decoys, g, 31);
  A.rightCols(fillers) = random_columns(m, fillers, 37);
  VecX b = A.col(0) + A.col(1);
  for (int k = 0; k < g; ++k) b += 0.05 * A.col(first_g + k);

  CubatureSettings s;
  s.tolerance = 0;
  s.max_samples = 45;
  s.candidates = n;
  s.samples_per_iteration = 40;
  const CubatureResult r = optimize_cubature(columns_of(A), n, b, s);
  expect_valid(A, b, r, 45);
  expect_nnls_optimal(A, b, r);
  ASSERT_GE(r.history.size(), 2u);
  EXPECT_EQ(r.history[0].first, 2);       // 40 added, 38 decoys pruned
  EXPECT_EQ(r.history[1].first, 2 + g);   // then the g_k stay and the fillers go
  std::map<int, double> w;
  for (std::size_t i = 0; i < r.elements.size(); ++i) w[r.elements[i]] = r.weights(int(i));
  ASSERT_EQ(int(w.size()), 2 + g);
  EXPECT_NEAR(w[0], 1.0, 1e-12);
  EXPECT_NEAR(w[1], 1.0, 1e-12);
  for (int k = 0; k < g; ++k) EXPECT_NEAR(w[first_g + k], 0.05, 1e-12) << k;
  EXPECT_LE(r.relative_error, 1e-14);
}

TEST(CubatureOptimization, SameSeedSameResult) {
  const MatX A = trend_columns(50, 300, 9);
  const VecX b = A.rowwise().sum();
  CubatureSettings s;
  s.tolerance = 1e-3;
  s.max_samples = 30;
  s.candidates = 20;
  const CubatureResult r1 = optimize_cubature(columns_of(A), 300, b, s);
  const CubatureResult r2 = optimize_cubature(columns_of(A), 300, b, s);
  EXPECT_EQ(r1.elements, r2.elements);
  EXPECT_EQ(r1.weights, r2.weights);  // bitwise
  EXPECT_EQ(r1.history, r2.history);

  bool some_differ = false;
  for (std::uint64_t seed = 2; seed <= 6; ++seed) {
    CubatureSettings t = s;
    t.seed = seed;
    const CubatureResult r = optimize_cubature(columns_of(A), 300, b, t);
    expect_valid(A, b, r, 30);
    some_differ = some_differ || r.elements != r1.elements;
  }
  EXPECT_TRUE(some_differ);
}

TEST(CubatureOptimization, RespectsSampleBudget) {
  const MatX A = trend_columns(60, 200, 11);
  const VecX b = A.rowwise().sum();
  for (int per : {1, 3, 10}) {
    CubatureSettings s;
    s.tolerance = 0;
    s.max_samples = 7;
    s.candidates = 50;
    s.samples_per_iteration = per;
    const CubatureResult r = optimize_cubature(columns_of(A), 200, b, s);
    expect_valid(A, b, r, 7);
    expect_nnls_optimal(A, b, r);
    EXPECT_EQ(r.elements.size(), 7u) << per;
    for (const auto& [n, err] : r.history) EXPECT_LE(n, 7);
  }
  CubatureSettings none;
  none.max_samples = 0;
  const CubatureResult r = optimize_cubature(columns_of(A), 200, b, none);
  EXPECT_TRUE(r.elements.empty());
  EXPECT_EQ(r.relative_error, 1.0);
  EXPECT_EQ(r.column_evaluations, 0);
}

TEST(CubatureOptimization, StopsAtTolerance) {
  const MatX A = trend_columns(60, 300, 13);
  const VecX b = A.rowwise().sum();
  CubatureSettings s;
  s.tolerance = 0.02;
  const CubatureResult r = optimize_cubature(columns_of(A), 300, b, s);
  expect_valid(A, b, r, s.max_samples);
  EXPECT_LE(r.relative_error, 0.02);
  // It stops at the first iteration that meets the tolerance.
  for (std::size_t i = 0; i + 1 < r.history.size(); ++i) EXPECT_GT(r.history[i].second, 0.02);
}

// A least size keeps the greedy loop selecting past the tolerance; the result is still the
// NNLS optimum on its selection, and never worse than the rule that stopped at the tolerance.
TEST(CubatureOptimization, MinSamplesKeepsSelectingPastTheTolerance) {
  const MatX A = trend_columns(60, 300, 13);
  const VecX b = A.rowwise().sum();
  CubatureSettings s;
  s.tolerance = 0.02;
  const CubatureResult stopped = optimize_cubature(columns_of(A), 300, b, s);
  s.min_samples = int(stopped.elements.size()) + 15;
  const CubatureResult r = optimize_cubature(columns_of(A), 300, b, s);
  expect_valid(A, b, r, s.max_samples);
  expect_nnls_optimal(A, b, r);
  EXPECT_GE(int(r.elements.size()), s.min_samples);
  EXPECT_LT(r.relative_error, stopped.relative_error);
  s.min_samples = 1000;  // past the budget: the budget wins
  s.max_samples = 40;
  EXPECT_EQ(int(optimize_cubature(columns_of(A), 300, b, s).elements.size()), 40);
}

TEST(CubatureOptimization, FitsMomentsLikeAQuadratureRule) {
  // Elements are 1000 cells of [0, 1]; element e contributes ∫_cell x^p dx for p = 0..9, and the
  // exact integrals are 1/(p+1). A non-negative rule with ≤ 10 nodes exists (Carathéodory).
  const int cells = 1000, moments = 10;
  auto column = [&](int e, Eigen::Ref<VecX> out) {
    const double a = double(e) / cells, c = double(e + 1) / cells;
    for (int p = 0; p < moments; ++p) out(p) = (std::pow(c, p + 1) - std::pow(a, p + 1)) / (p + 1);
  };
  VecX b(moments);
  for (int p = 0; p < moments; ++p) b(p) = 1.0 / (p + 1);
  CubatureSettings s;
  s.tolerance = 1e-6;
  s.max_samples = 40;
  s.candidates = 200;
  const CubatureResult r = optimize_cubature(column, cells, b, s);
  EXPECT_LE(r.relative_error, 1e-6);
  EXPECT_LE(r.elements.size(), 20u);
  // Weights act as cell-count multipliers: the total length is the zeroth moment.
  double length = 0;
  for (std::size_t i = 0; i < r.elements.size(); ++i) length += r.weights(int(i)) / cells;
  EXPECT_NEAR(length, 1.0, 1e-5);
}

TEST(CubatureOptimization, ZeroTargetGivesEmptyRule) {
  const MatX A = random_columns(10, 5, 1);
  const CubatureResult r = optimize_cubature(columns_of(A), 5, VecX::Zero(10), CubatureSettings{});
  EXPECT_TRUE(r.elements.empty());
  EXPECT_EQ(r.weights.size(), 0);
  EXPECT_EQ(r.relative_error, 0.0);
}

TEST(CubatureOptimization, StopsWhenNoElementCanHelp) {
  // Every column is anti-correlated with b: the best non-negative rule is empty.
  const MatX A = -random_columns(20, 10, 2).cwiseAbs();
  const VecX b = VecX::Ones(20);
  CubatureSettings s;
  s.tolerance = 0;
  s.candidates = 3;
  const CubatureResult r = optimize_cubature(columns_of(A), 10, b, s);
  EXPECT_TRUE(r.elements.empty());
  EXPECT_EQ(r.relative_error, 1.0);
  EXPECT_EQ(r.column_evaluations, 10);  // every element scored once, then it gives up
}

}  // namespace
}  // namespace quilt
