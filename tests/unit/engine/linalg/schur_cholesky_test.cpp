// SchurCholesky checks: solutions against Eigen's dense LLT on block-sparse SPD matrices with
// a sparse trailing block (a 3D grid Laplacian's pattern, as a full-space domain's), leading
// blocks coupled to it and to each other; the Schur fill between coupled blocks that were not
// neighbours; that entries outside the pattern are never read; and rejection of matrices whose
// trailing block or whose Schur complement is not positive definite.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <algorithm>
#include <random>
#include <vector>

#include <Eigen/Cholesky>

#include "quilt/engine/linalg/schur_cholesky.hpp"

namespace quilt {
namespace {

struct Problem {
  SchurPattern pattern;
  MatX A;  // dense storage; NaN outside the pattern when asked
};

// Leading blocks of `sizes`, neighbours `pairs`; trailing block: a g × g × g grid with 3 dofs per
// node joined to its 6 neighbours; block b couples to the first `couple_rows` trailing rows
// starting at `couple_at[b]` (−1: not coupled). Strictly diagonally dominant, so SPD.
Problem make_problem(const std::vector<int>& sizes, const std::vector<std::pair<int, int>>& pairs, int g,
                     const std::vector<int>& couple_at, int couple_rows, bool nan_outside, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Problem p;
  p.pattern.dense.sizes = sizes;
  p.pattern.dense.off_diagonal = pairs;
  std::vector<int> off(sizes.size() + 1, 0);
  for (std::size_t i = 0; i < sizes.size(); ++i) off[i + 1] = off[i] + sizes[i];
  const int nd = off.back(), nodes = g * g * g, ns = 3 * nodes, n = nd + ns;
  MatX mask = MatX::Zero(n, n);
  p.A = MatX::Zero(n, n);
  auto set = [&](int i, int j, double v) {
    p.A(i, j) = p.A(j, i) = v;
    mask(i, j) = mask(j, i) = 1;
  };
  auto block = [&](int r0, int nr, int c0, int nc) {
    for (int i = 0; i < nr; ++i)
      for (int j = 0; j < nc; ++j) set(r0 + i, c0 + j, u(rng));
  };
  for (std::size_t b = 0; b < sizes.size(); ++b) block(off[b], sizes[b], off[b], sizes[b]);
  for (auto [a, b] : pairs) block(off[a], sizes[a], off[b], sizes[b]);
  std::vector<Eigen::Triplet<double>> trip;
  auto node = [&](int x, int y, int z) { return (x * g + y) * g + z; };
  for (int x = 0; x < g; ++x)
    for (int y = 0; y < g; ++y)
      for (int z = 0; z < g; ++z) {
        const int a = node(x, y, z);
        std::vector<int> nb{a};
        if (x + 1 < g) nb.push_back(node(x + 1, y, z));
        if (y + 1 < g) nb.push_back(node(x, y + 1, z));
        if (z + 1 < g) nb.push_back(node(x, y, z + 1));
        for (int b : nb) block(nd + 3 * a, 3, nd + 3 * b, 3);
      }
  for (std::size_t b = 0; b < sizes.size(); ++b)
    if (couple_at[b] >= 0) {
      block(off[b], sizes[b], nd + couple_at[b], couple_rows);
      p.pattern.coupled.push_back(static_cast<int>(b));
    }
  for (int i = 0; i < n; ++i) p.A(i, i) = p.A.row(i).cwiseAbs().sum() + 1.0;
  for (int j = 0; j < ns; ++j)
    for (int i = 0; i < ns; ++i)
      if (mask(nd + i, nd + j) != 0) trip.emplace_back(i, j, 1.0);
  p.pattern.sparse.resize(ns, ns);
  p.pattern.sparse.setFromTriplets(trip.begin(), trip.end());
  // Everything outside the pattern, but for the coupled blocks' columns in the trailing rows
  // (A_sd, which factorize reads whole).
  std::vector<char> coupled_col(static_cast<std::size_t>(n), 0);
  for (int b : p.pattern.coupled) std::fill_n(coupled_col.begin() + off[b], sizes[b], 1);
  if (nan_outside)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        if (mask(i, j) == 0 && !(i >= nd && coupled_col[j])) p.A(i, j) = std::numeric_limits<double>::quiet_NaN();
  return p;
}

double relative_error(const Problem& p, SchurCholesky& s, unsigned seed) {
  MatX clean = p.A.unaryExpr([](double v) { return std::isnan(v) ? 0.0 : v; });
  std::mt19937 rng(seed);
  std::normal_distribution<double> gauss;
  VecX b(clean.rows());
  for (Eigen::Index i = 0; i < b.size(); ++i) b[i] = gauss(rng);
  const VecX expected = clean.llt().solve(b);
  VecX x = b;
  s.solve(x);
  return (x - expected).cwiseAbs().maxCoeff() / expected.cwiseAbs().maxCoeff();
}

TEST(SchurCholesky, SolvesLikeDenseCholeskyWithCoupledAndUncoupledBlocks) {
  // Blocks 0–1–2 a chain; 1 and 3 coupled to the sparse block (not neighbours: Schur fill);
  // block 2 not coupled, so its rows of Z are never formed.
  const Problem p = make_problem({6, 9, 5, 4}, {{0, 1}, {1, 2}}, 4, {-1, 0, -1, 150}, 12, false, 3);
  SchurCholesky s;
  s.analyze(p.pattern);
  EXPECT_EQ(s.dimension(), 24 + 3 * 64);
  EXPECT_EQ(s.coupled_columns(), 9 + 4);
  ASSERT_TRUE(s.factorize(p.A));
  EXPECT_LT(relative_error(p, s, 11), 1e-12);
  // A second factorization of new values on the same pattern.
  const Problem q = make_problem({6, 9, 5, 4}, {{0, 1}, {1, 2}}, 4, {-1, 0, -1, 150}, 12, false, 4);
  ASSERT_TRUE(s.factorize(q.A));
  EXPECT_LT(relative_error(q, s, 12), 1e-12);
}

TEST(SchurCholesky, ReadsOnlyThePattern) {
  const Problem p = make_problem({5, 7}, {{0, 1}}, 3, {0, 30}, 9, true, 5);
  SchurCholesky s;
  s.analyze(p.pattern);
  ASSERT_TRUE(s.factorize(p.A));
  EXPECT_LT(relative_error(p, s, 13), 1e-12);
}

TEST(SchurCholesky, RefusesIndefiniteTrailingBlockAndIndefiniteComplement) {
  Problem p = make_problem({5, 7}, {{0, 1}}, 3, {0, 30}, 9, false, 6);
  SchurCholesky s;
  s.analyze(p.pattern);
  const int nd = 12;
  MatX bad = p.A;
  bad(nd + 20, nd + 20) = -1e3;  // the sparse block indefinite
  EXPECT_FALSE(s.factorize(bad));
  // A_dd definite alone, but not once the trailing block's coupling is taken off: with
  // A_sd = c e, A_dd − A_ds A_ss⁻¹ A_sd loses about c² / A_ss on its diagonal.
  bad = p.A;
  for (int k = 0; k < 9; ++k) bad(nd + 30 + k, 0) = bad(0, nd + 30 + k) = 1e3;
  bad(0, 0) = 10.0 + bad.row(0).head(nd).cwiseAbs().sum();
  EXPECT_FALSE(s.factorize(bad));
  EXPECT_TRUE(s.factorize(p.A));  // and it recovers on a definite matrix
  EXPECT_LT(relative_error(p, s, 14), 1e-12);
}

}  // namespace
}  // namespace quilt
