// BlockCholesky checks: solutions against Eigen's dense LLT/LU, the fill predicted by the
// symbolic elimination (zero on chains, stars and trees under minimum degree, one block on a
// 4-cycle, a leaf clique under natural order on a star) against the block structure of a dense
// factor, rejection of indefinite and non-finite matrices, and that only pattern blocks are read.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/LU>

#include "quilt/engine/linalg/block_cholesky.hpp"

namespace quilt {
namespace {

std::vector<int> block_offsets(const std::vector<int>& sizes) {
  std::vector<int> off(sizes.size() + 1, 0);
  for (std::size_t i = 0; i < sizes.size(); ++i) off[i + 1] = off[i] + sizes[i];
  return off;
}

std::set<std::pair<int, int>> edge_set(const BlockPattern& p) {
  std::set<std::pair<int, int>> e;
  for (auto [i, j] : p.off_diagonal)
    if (i != j) e.insert({std::min(i, j), std::max(i, j)});
  return e;
}

/// Symmetric and strictly diagonally dominant with a positive diagonal (hence SPD), nonzero
/// only on the pattern's blocks.
MatX random_spd(const BlockPattern& p, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const std::vector<int> off = block_offsets(p.sizes);
  const int n = off.back();
  MatX A = MatX::Zero(n, n);
  auto fill = [&](int bi, int bj) {
    for (int r = 0; r < p.sizes[bi]; ++r)
      for (int c = 0; c < p.sizes[bj]; ++c) {
        const double v = u(rng);
        A(off[bi] + r, off[bj] + c) = v;
        A(off[bj] + c, off[bi] + r) = v;
      }
  };
  for (int b = 0; b < static_cast<int>(p.sizes.size()); ++b) fill(b, b);
  for (auto [i, j] : edge_set(p)) fill(i, j);
  for (int r = 0; r < n; ++r) A(r, r) = A.row(r).cwiseAbs().sum() + 1.0;
  return A;
}

VecX random_vector(int n, std::mt19937& rng) {
  std::normal_distribution<double> g;
  VecX v(n);
  for (int i = 0; i < n; ++i) v[i] = g(rng);
  return v;
}

double relative_error(const VecX& x, const VecX& ref) { return (x - ref).norm() / ref.norm(); }

/// Factorizes and solves with BlockCholesky and compares with a dense LLT.
void expect_solves_like_dense(BlockCholesky& bc, const MatX& A, std::mt19937& rng) {
  ASSERT_TRUE(bc.factorize(A));
  const VecX b = random_vector(static_cast<int>(A.rows()), rng);
  Eigen::LLT<MatX> dense(A);
  ASSERT_EQ(dense.info(), Eigen::Success);
  const VecX ref = dense.solve(b);
  VecX x = b;
  bc.solve(x);
  EXPECT_LT(relative_error(x, ref), 1e-10);
}

/// Off-diagonal blocks of the dense Cholesky factor of the block-permuted A that are nonzero
/// although A's block is zero: an independent count of the structural fill (random values make
/// numerical cancellation to an exact zero practically impossible).
struct DenseFactorBlocks {
  int fill = 0;
  std::int64_t nonzeros = 0;  // lower-triangle storage of the nonzero blocks, as in the API
};
DenseFactorBlocks dense_factor_blocks(const MatX& A, const BlockPattern& p,
                                      const std::vector<int>& order) {
  const std::vector<int> off = block_offsets(p.sizes);
  const int nb = static_cast<int>(order.size());
  std::vector<int> poff(nb + 1, 0);
  for (int k = 0; k < nb; ++k) poff[k + 1] = poff[k] + p.sizes[order[k]];
  const int n = poff.back();
  MatX PA(n, n);
  for (int a = 0; a < nb; ++a)
    for (int b = 0; b < nb; ++b)
      PA.block(poff[a], poff[b], p.sizes[order[a]], p.sizes[order[b]]) =
          A.block(off[order[a]], off[order[b]], p.sizes[order[a]], p.sizes[order[b]]);
  Eigen::LLT<MatX> llt(PA);
  const MatX L = llt.matrixL();
  const auto edges = edge_set(p);
  DenseFactorBlocks out;
  for (int k = 0; k < nb; ++k) {
    const std::int64_t nk = p.sizes[order[k]];
    out.nonzeros += nk * (nk + 1) / 2;
    for (int i = k + 1; i < nb; ++i) {
      const auto blk = L.block(poff[i], poff[k], p.sizes[order[i]], nk);
      if (blk.cwiseAbs().maxCoeff() == 0.0) continue;
      out.nonzeros += blk.size();
      const int u = std::min(order[i], order[k]), v = std::max(order[i], order[k]);
      if (!edges.count({u, v})) ++out.fill;
    }
  }
  return out;
}

BlockPattern chain(const std::vector<int>& sizes) {
  BlockPattern p{sizes, {}};
  for (int i = 0; i + 1 < static_cast<int>(sizes.size()); ++i) p.off_diagonal.push_back({i, i + 1});
  return p;
}

BlockPattern star(int leaves, int size) {
  BlockPattern p{std::vector<int>(leaves + 1, size), {}};
  for (int i = 1; i <= leaves; ++i) p.off_diagonal.push_back({0, i});
  return p;
}

TEST(BlockCholesky, SingleBlockMatchesDenseLlt) {
  std::mt19937 rng(1);
  const BlockPattern p{{7}, {}};
  BlockCholesky bc;
  EXPECT_FALSE(bc.analyzed());
  bc.analyze(p);
  EXPECT_TRUE(bc.analyzed());
  EXPECT_EQ(bc.block_count(), 1);
  EXPECT_EQ(bc.dimension(), 7);
  EXPECT_EQ(bc.order(), std::vector<int>{0});
  EXPECT_EQ(bc.fill_blocks(), 0);
  EXPECT_EQ(bc.factor_nonzeros(), 7 * 8 / 2);
  expect_solves_like_dense(bc, random_spd(p, rng), rng);
  EXPECT_TRUE(bc.factorized());
}

TEST(BlockCholesky, ChainHasNoFillAndKeepsNaturalOrder) {
  std::mt19937 rng(2);
  const BlockPattern p = chain({3, 10, 1, 7, 12, 5, 9, 4});
  for (BlockOrdering ord : {BlockOrdering::MinimumDegree, BlockOrdering::Natural}) {
    BlockCholesky bc;
    bc.analyze(p, ord);
    EXPECT_EQ(bc.fill_blocks(), 0);
    // Both path ends have degree 1; the lowest-index tie-break peels from block 0.
    EXPECT_EQ(bc.order(), (std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7}));
    expect_solves_like_dense(bc, random_spd(p, rng), rng);
  }
}

TEST(BlockCholesky, StarMinimumDegreeEliminatesLeavesFirst) {
  std::mt19937 rng(3);
  const BlockPattern p = star(5, 6);
  BlockCholesky bc;
  bc.analyze(p);
  EXPECT_EQ(bc.fill_blocks(), 0);
  // Once four leaves are gone, the centre and leaf 5 both have degree 1: the tie goes to 0.
  EXPECT_EQ(bc.order(), (std::vector<int>{1, 2, 3, 4, 0, 5}));
  EXPECT_EQ(bc.factor_nonzeros(), 6 * 21 + 5 * 36);
  expect_solves_like_dense(bc, random_spd(p, rng), rng);
}

TEST(BlockCholesky, StarNaturalOrderingConnectsAllLeaves) {
  std::mt19937 rng(4);
  const BlockPattern p = star(5, 6);
  BlockCholesky bc;
  bc.analyze(p, BlockOrdering::Natural);
  EXPECT_EQ(bc.order(), (std::vector<int>{0, 1, 2, 3, 4, 5}));
  EXPECT_EQ(bc.fill_blocks(), 5 * 4 / 2);
  EXPECT_EQ(bc.factor_nonzeros(), 6 * 21 + (5 + 10) * 36);
  const MatX A = random_spd(p, rng);
  expect_solves_like_dense(bc, A, rng);
  const DenseFactorBlocks dense = dense_factor_blocks(A, p, bc.order());
  EXPECT_EQ(dense.fill, bc.fill_blocks());
  EXPECT_EQ(dense.nonzeros, bc.factor_nonzeros());
}

TEST(BlockCholesky, RandomTreesHaveNoFill) {
  for (unsigned seed = 0; seed < 8; ++seed) {
    std::mt19937 rng(100 + seed);
    const int nb = 25;
    BlockPattern p;
    std::uniform_int_distribution<int> size(1, 8);
    for (int i = 0; i < nb; ++i) p.sizes.push_back(size(rng));
    for (int i = 1; i < nb; ++i)
      p.off_diagonal.push_back({std::uniform_int_distribution<int>(0, i - 1)(rng), i});
    BlockCholesky bc;
    bc.analyze(p);
    EXPECT_EQ(bc.fill_blocks(), 0) << "seed " << seed;
    expect_solves_like_dense(bc, random_spd(p, rng), rng);
  }
}

TEST(BlockCholesky, FourCycleFillsOneBlock) {
  std::mt19937 rng(5);
  const BlockPattern p{{4, 5, 6, 3}, {{0, 1}, {1, 2}, {2, 3}, {3, 0}}};
  BlockCholesky bc;
  bc.analyze(p);
  EXPECT_EQ(bc.fill_blocks(), 1);
  EXPECT_EQ(bc.order().front(), 0);
  // Eliminating 0 joins 1 and 3: L has blocks (1,0), (3,0), (2,1), (3,1) fill, (3,2).
  EXPECT_EQ(bc.factor_nonzeros(), (10 + 15 + 21 + 6) + (5 * 4 + 3 * 4 + 6 * 5 + 3 * 5 + 3 * 6));
  const MatX A = random_spd(p, rng);
  expect_solves_like_dense(bc, A, rng);
  EXPECT_EQ(dense_factor_blocks(A, p, bc.order()).fill, 1);
}

TEST(BlockCholesky, RandomGraphsMatchDenseFactorStructure) {
  for (unsigned seed = 0; seed < 12; ++seed) {
    std::mt19937 rng(200 + seed);
    const int nb = 14;
    BlockPattern p;
    std::uniform_int_distribution<int> size(1, 6);
    std::bernoulli_distribution edge(0.2);
    for (int i = 0; i < nb; ++i) p.sizes.push_back(size(rng));
    for (int i = 0; i < nb; ++i)
      for (int j = i + 1; j < nb; ++j)
        if (edge(rng)) p.off_diagonal.push_back({j, i});
    const MatX A = random_spd(p, rng);
    for (BlockOrdering ord : {BlockOrdering::Natural, BlockOrdering::MinimumDegree}) {
      BlockCholesky bc;
      bc.analyze(p, ord);
      std::vector<int> sorted = bc.order();
      std::sort(sorted.begin(), sorted.end());
      for (int i = 0; i < nb; ++i) ASSERT_EQ(sorted[i], i) << "order is not a permutation";
      const DenseFactorBlocks dense = dense_factor_blocks(A, p, bc.order());
      EXPECT_EQ(bc.fill_blocks(), dense.fill) << "seed " << seed;
      EXPECT_EQ(bc.factor_nonzeros(), dense.nonzeros) << "seed " << seed;
      expect_solves_like_dense(bc, A, rng);
    }
  }
}

TEST(BlockCholesky, FactorNonzerosCountsLowerTriangle) {
  BlockCholesky bc;
  bc.analyze(chain({2, 3, 4}));
  // Diagonal 3 + 6 + 10, off-diagonal (1,0) 3×2 and (2,1) 4×3.
  EXPECT_EQ(bc.factor_nonzeros(), 37);
  bc.analyze(chain(std::vector<int>(100, 10)));
  EXPECT_EQ(bc.factor_nonzeros(), 100 * 55 + 99 * 100);
  EXPECT_EQ(bc.dimension(), 1000);
}

TEST(BlockCholesky, IndefiniteMatrixIsRejected) {
  BlockCholesky bc;
  bc.analyze(chain({1, 1}));
  MatX A(2, 2);
  A << 1, 2, 2, 1;  // the first pivot is fine, the Schur complement 1 - 4 is not
  EXPECT_FALSE(bc.factorize(A));
  EXPECT_FALSE(bc.factorized());
  A << -1, 0, 0, 1;
  EXPECT_FALSE(bc.factorize(A));

  // Shifted so that every diagonal block stays positive definite but A does not: the failure
  // can only come from a Schur complement further down the chain.
  std::mt19937 rng(6);
  const BlockPattern p = chain({5, 5, 5, 5, 5, 5});
  MatX S = random_spd(p, rng);
  const double lambda_min = Eigen::SelfAdjointEigenSolver<MatX>(S).eigenvalues()[0];
  double block_min = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 6; ++k)
    block_min = std::min(
        block_min, Eigen::SelfAdjointEigenSolver<MatX>(S.block(5 * k, 5 * k, 5, 5)).eigenvalues()[0]);
  ASSERT_LT(lambda_min + 1e-3, block_min);
  const double shift = 0.5 * (lambda_min + block_min);
  S.diagonal().array() -= shift;
  bc.analyze(p);
  EXPECT_FALSE(bc.factorize(S));
  S.diagonal().array() += shift;
  EXPECT_TRUE(bc.factorize(S)) << "a failed factorize must not poison the next one";
  expect_solves_like_dense(bc, S, rng);
}

TEST(BlockCholesky, NonFiniteEntryIsRejected) {
  std::mt19937 rng(7);
  const BlockPattern p = chain({4, 4, 4});
  MatX A = random_spd(p, rng);
  BlockCholesky bc;
  bc.analyze(p);
  A(5, 1) = A(1, 5) = std::numeric_limits<double>::quiet_NaN();  // in block (1,0)
  EXPECT_FALSE(bc.factorize(A));
  A = random_spd(p, rng);
  A(10, 9) = A(9, 10) = std::numeric_limits<double>::quiet_NaN();  // inside diagonal block 2
  EXPECT_FALSE(bc.factorize(A));
}

/// Garbage (including NaN and inf) in every block outside the pattern must leave the solution
/// bit-for-bit unchanged.
void expect_outside_pattern_ignored(const BlockPattern& p, BlockOrdering ordering,
                                    std::mt19937& rng) {
  const std::vector<int> off = block_offsets(p.sizes);
  const int nb = static_cast<int>(p.sizes.size());
  const auto edges = edge_set(p);
  const MatX A = random_spd(p, rng);
  const VecX b = random_vector(static_cast<int>(A.rows()), rng);
  BlockCholesky bc;
  bc.analyze(p, ordering);
  ASSERT_TRUE(bc.factorize(A));
  VecX clean = b;
  bc.solve(clean);

  MatX G = A;
  std::uniform_real_distribution<double> u(-100.0, 100.0);
  int garbage_blocks = 0;
  for (int i = 0; i < nb; ++i)
    for (int j = 0; j < nb; ++j) {
      if (i == j || edges.count({std::min(i, j), std::max(i, j)})) continue;
      ++garbage_blocks;
      for (int r = 0; r < p.sizes[i]; ++r)
        for (int c = 0; c < p.sizes[j]; ++c) G(off[i] + r, off[j] + c) = u(rng);
      G(off[i], off[j]) = (i + j) % 2 ? std::numeric_limits<double>::quiet_NaN()
                                       : std::numeric_limits<double>::infinity();
    }
  ASSERT_GT(garbage_blocks, 0);
  ASSERT_TRUE(bc.factorize(G));
  VecX garbage = b;
  bc.solve(garbage);
  EXPECT_TRUE((clean.array() == garbage.array()).all()) << "an entry outside the pattern was read";

  // Of a diagonal block only the lower triangle is read.
  for (int k = 0; k < nb; ++k)
    if (p.sizes[k] > 1) G(off[k], off[k] + 1) = std::numeric_limits<double>::quiet_NaN();
  ASSERT_TRUE(bc.factorize(G));
  garbage = b;
  bc.solve(garbage);
  EXPECT_TRUE((clean.array() == garbage.array()).all());
}

TEST(BlockCholesky, EntriesOutsidePatternAreIgnored) {
  std::mt19937 rng(8);
  expect_outside_pattern_ignored(chain({3, 4, 5, 2}), BlockOrdering::MinimumDegree, rng);
  // With fill: the fill blocks of L sit exactly where A holds garbage, so they must start from
  // zero rather than from A.
  expect_outside_pattern_ignored(star(4, 3), BlockOrdering::Natural, rng);
  expect_outside_pattern_ignored(BlockPattern{{4, 5, 6, 3}, {{0, 1}, {1, 2}, {2, 3}, {3, 0}}},
                                 BlockOrdering::MinimumDegree, rng);
}

TEST(BlockCholesky, SolveTwiceAfterOneFactorize) {
  std::mt19937 rng(9);
  const BlockPattern p{{6, 2, 8, 5, 3}, {{0, 1}, {1, 2}, {2, 0}, {3, 4}, {4, 1}}};
  const MatX A = random_spd(p, rng);
  BlockCholesky bc;
  bc.analyze(p);
  ASSERT_TRUE(bc.factorize(A));
  Eigen::PartialPivLU<MatX> lu(A);
  for (int rep = 0; rep < 2; ++rep) {
    const VecX b = random_vector(static_cast<int>(A.rows()), rng);
    VecX x = b;
    bc.solve(x);
    EXPECT_LT(relative_error(x, lu.solve(b)), 1e-10) << "rep " << rep;
  }
  const VecX b = random_vector(static_cast<int>(A.rows()), rng);
  VecX x1 = b, x2 = b;
  bc.solve(x1);
  bc.solve(x2);
  EXPECT_TRUE((x1.array() == x2.array()).all());
}

TEST(BlockCholesky, RefactorizeSamePatternWithNewValues) {
  std::mt19937 rng(10);
  const BlockPattern p{{4, 5, 6, 3}, {{0, 1}, {1, 2}, {2, 3}, {3, 0}}};  // with fill
  BlockCholesky bc;
  bc.analyze(p);
  expect_solves_like_dense(bc, random_spd(p, rng), rng);
  // The fill block must be re-zeroed, not accumulate the previous factor's values.
  expect_solves_like_dense(bc, random_spd(p, rng), rng);
}

TEST(BlockCholesky, DuplicateAndReversedPairsAreMerged) {
  std::mt19937 rng(11);
  const BlockPattern clean = chain({3, 4, 5});
  const BlockPattern messy{{3, 4, 5}, {{1, 0}, {0, 1}, {0, 1}, {2, 1}, {1, 1}}};
  BlockCholesky a, b;
  a.analyze(clean);
  b.analyze(messy);
  EXPECT_EQ(a.order(), b.order());
  EXPECT_EQ(a.fill_blocks(), b.fill_blocks());
  EXPECT_EQ(a.factor_nonzeros(), b.factor_nonzeros());
  expect_solves_like_dense(b, random_spd(clean, rng), rng);
}

TEST(BlockCholesky, ChainFromBidiagonalFactorNotDiagonallyDominant) {
  // A = C Cᵀ + δI with C lower block-bidiagonal is block tridiagonal and SPD without being
  // diagonally dominant.
  std::mt19937 rng(12);
  const BlockPattern p = chain({6, 9, 4, 8, 7, 5, 10});
  const std::vector<int> off = block_offsets(p.sizes);
  const int n = off.back(), nb = static_cast<int>(p.sizes.size());
  std::normal_distribution<double> g;
  MatX C = MatX::Zero(n, n);
  for (int k = 0; k < nb; ++k) {
    for (int r = 0; r < p.sizes[k]; ++r) {
      for (int c = 0; c < p.sizes[k]; ++c) C(off[k] + r, off[k] + c) = g(rng);
      if (k > 0)
        for (int c = 0; c < p.sizes[k - 1]; ++c) C(off[k] + r, off[k - 1] + c) = g(rng);
    }
  }
  const MatX A = C * C.transpose() + 0.1 * MatX::Identity(n, n);
  for (int i = 0; i < nb; ++i)
    for (int j = 0; j < nb; ++j)
      if (std::abs(i - j) > 1) {
        ASSERT_EQ(A.block(off[i], off[j], p.sizes[i], p.sizes[j]).cwiseAbs().maxCoeff(), 0.0);
      }
  BlockCholesky bc;
  bc.analyze(p);
  ASSERT_TRUE(bc.factorize(A));
  const VecX b = random_vector(n, rng);
  VecX x = b;
  bc.solve(x);
  EXPECT_LT(relative_error(x, Eigen::PartialPivLU<MatX>(A).solve(b)), 1e-10);
  EXPECT_LT((A * x - b).norm() / b.norm(), 1e-12);
}

TEST(BlockCholesky, TypicalDomainSizes) {
  // 16 domains of 20–50 unknowns on a 4×4 grid: a graph with cycles, as a scene would give.
  std::mt19937 rng(13);
  BlockPattern p;
  std::uniform_int_distribution<int> size(20, 50);
  for (int i = 0; i < 16; ++i) p.sizes.push_back(size(rng));
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) {
      if (c + 1 < 4) p.off_diagonal.push_back({4 * r + c, 4 * r + c + 1});
      if (r + 1 < 4) p.off_diagonal.push_back({4 * r + c, 4 * (r + 1) + c});
    }
  BlockCholesky md, nat;
  md.analyze(p);
  nat.analyze(p, BlockOrdering::Natural);
  EXPECT_LE(md.factor_nonzeros(), nat.factor_nonzeros());
  const MatX A = random_spd(p, rng);
  expect_solves_like_dense(md, A, rng);
  EXPECT_EQ(dense_factor_blocks(A, p, md.order()).fill, md.fill_blocks());
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// The block LU on asymmetric matrices with a block pattern (the full tangent of the unified
// system): M + a skew and an asymmetric part, against dense partial-pivot LU.
TEST(BlockLu, AsymmetricMatricesSolveLikeDenseLu) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 6; ++trial) {
    BlockPattern p;
    std::uniform_int_distribution<int> size(1, 9);
    const int nb = 3 + trial;
    for (int i = 0; i < nb; ++i) p.sizes.push_back(size(rng));
    for (int i = 1; i < nb; ++i) p.off_diagonal.emplace_back(i - 1, i);  // a chain
    if (trial % 2) p.off_diagonal.emplace_back(0, nb - 1);                  // and a cycle (fill)
    MatX A = random_spd(p, rng);
    const auto offs = block_offsets(p.sizes);
    std::normal_distribution<double> g(0.0, 0.3);
    for (int i = 0; i < nb; ++i)
      for (int r = 0; r < p.sizes[i]; ++r)
        for (int c = 0; c < p.sizes[i]; ++c) A(offs[i] + r, offs[i] + c) += (r < c ? 1.0 : 0.0) * g(rng);
    for (const auto& [i, j] : edge_set(p))
      for (int r = 0; r < p.sizes[i]; ++r)
        for (int c = 0; c < p.sizes[j]; ++c) A(offs[i] + r, offs[j] + c) += g(rng);
    BlockCholesky bc;
    bc.analyze(p);
    ASSERT_TRUE(bc.factorize_lu(A));
    const VecX b = random_vector(static_cast<int>(A.rows()), rng);
    VecX x = b;
    bc.solve_lu(x);
    const VecX ref = A.partialPivLu().solve(b);
    EXPECT_LT(relative_error(x, ref), 1e-11) << "trial " << trial;
    EXPECT_LT((A * x - b).norm(), 1e-10 * b.norm());
  }
}

TEST(BlockLu, SingularDiagonalBlockIsRejected) {
  BlockPattern p;
  p.sizes = {2, 2};
  p.off_diagonal = {{0, 1}};
  MatX A = MatX::Identity(4, 4);
  A.block(0, 0, 2, 2).setZero();  // a zero diagonal block with no coupling to pivot on
  A(0, 2) = A(2, 0) = 0.0;
  BlockCholesky bc;
  bc.analyze(p);
  EXPECT_FALSE(bc.factorize_lu(A));
  EXPECT_FALSE(bc.lu_factorized());
}

}  // namespace
}  // namespace quilt
