// solve_nnls checks. Optimality is tested through the KKT conditions (what NNLS promises) and
// against independent references: Eigen's QR when the unconstrained optimum is feasible,
// brute-force enumeration of supports for n ≤ 8, and long projected-gradient runs for larger
// problems, on over- and underdetermined, rank-deficient and badly scaled matrices.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include <Eigen/Eigenvalues>
#include <Eigen/QR>

#include "quilt/engine/linalg/nnls.hpp"

namespace quilt {
namespace {

MatX random_matrix(int rows, int cols, std::mt19937_64& rng) {
  std::normal_distribution<double> g;
  MatX A(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) A(i, j) = g(rng);
  return A;
}

VecX random_vector(int n, std::mt19937_64& rng) { return random_matrix(n, 1, rng).col(0); }

/// x ≥ 0; g = Aᵀ(b − Ax) ≤ tol on the zero entries and |g| ≤ tol on the positive ones.
void expect_kkt(const MatX& A, const VecX& b, const VecX& x, double tol) {
  ASSERT_EQ(x.size(), A.cols());
  const VecX g = A.transpose() * (b - A * x);
  for (int i = 0; i < x.size(); ++i) {
    EXPECT_GE(x(i), 0.0) << "i=" << i;
    if (x(i) == 0)
      EXPECT_LE(g(i), tol) << "i=" << i;
    else
      EXPECT_LE(std::abs(g(i)), tol) << "i=" << i << " x=" << x(i);
  }
}

double objective(const MatX& A, const VecX& b, const VecX& x) { return (A * x - b).norm(); }

/// Global optimum by enumerating every support with independent columns (an optimal support of
/// that kind always exists) and keeping the best feasible unconstrained solution on it.
double brute_force_objective(const MatX& A, const VecX& b) {
  const int n = int(A.cols());
  double best = b.norm();
  for (unsigned mask = 1; mask < (1u << n); ++mask) {
    std::vector<int> cols;
    for (int j = 0; j < n; ++j)
      if (mask & (1u << j)) cols.push_back(j);
    MatX As(A.rows(), int(cols.size()));
    for (std::size_t k = 0; k < cols.size(); ++k) As.col(int(k)) = A.col(cols[k]);
    Eigen::ColPivHouseholderQR<MatX> qr(As);
    if (qr.rank() < As.cols()) continue;
    const VecX xs = qr.solve(b);
    if (xs.minCoeff() < 0) continue;
    best = std::min(best, (As * xs - b).norm());
  }
  return best;
}

/// Projected gradient x ← max(0, x − ∇/L), run long enough to be near the optimum; NNLS must be
/// at least as good.
double projected_gradient_objective(const MatX& A, const VecX& b, int iterations) {
  const MatX AtA = A.transpose() * A;
  const VecX Atb = A.transpose() * b;
  const double L = Eigen::SelfAdjointEigenSolver<MatX>(AtA).eigenvalues().maxCoeff();
  VecX x = VecX::Zero(A.cols());
  for (int it = 0; it < iterations; ++it) x = (x - (AtA * x - Atb) / L).cwiseMax(0.0);
  return objective(A, b, x);
}

TEST(Nnls, FeasibleUnconstrainedOptimumIsReturned) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 10; ++trial) {
    const MatX A = random_matrix(30, 6, rng);
    const VecX x_true = VecX::Constant(6, 1.0) + 0.5 * random_vector(6, rng).cwiseAbs();
    const VecX b = A * x_true + 0.01 * random_vector(30, rng);
    const VecX x_ls = A.colPivHouseholderQr().solve(b);
    ASSERT_GT(x_ls.minCoeff(), 0.0);
    const NnlsResult r = solve_nnls(A, b);
    EXPECT_TRUE(r.converged);
    EXPECT_LE((r.x - x_ls).lpNorm<Eigen::Infinity>(), 1e-10);
    EXPECT_NEAR(r.residual, objective(A, b, x_ls), 1e-12);
    EXPECT_EQ(r.iterations, 6);  // every column enters once, none leaves
  }
}

TEST(Nnls, KnownProblemWithActiveConstraint) {
  MatX A(3, 2);
  A << 1, 0, 0, 1, 1, 1;
  const VecX b = (VecX(3) << 2, -1, 1).finished();
  const NnlsResult r = solve_nnls(A, b);
  EXPECT_TRUE(r.converged);
  EXPECT_NEAR(r.x(0), 1.5, 1e-14);
  EXPECT_EQ(r.x(1), 0.0);
  EXPECT_NEAR(r.residual, std::sqrt(1.5), 1e-14);  // r = (0.5, −1, −0.5)
  expect_kkt(A, b, r.x, 1e-12);
}

TEST(Nnls, RandomOverdeterminedMatchesReferences) {
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 2 + trial % 7;  // 2..8
    const int m = n + 3 + trial % 5;
    const MatX A = random_matrix(m, n, rng);
    const VecX b = random_vector(m, rng);
    const NnlsResult r = solve_nnls(A, b);
    ASSERT_TRUE(r.converged) << trial;
    expect_kkt(A, b, r.x, 1e-9);
    EXPECT_NEAR(r.residual, objective(A, b, r.x), 1e-14);
    EXPECT_LE(r.residual, brute_force_objective(A, b) + 1e-10) << trial;
  }
  for (int trial = 0; trial < 10; ++trial) {
    const MatX A = random_matrix(60, 25, rng);
    const VecX b = random_vector(60, rng);
    const NnlsResult r = solve_nnls(A, b);
    ASSERT_TRUE(r.converged) << trial;
    expect_kkt(A, b, r.x, 1e-9);
    EXPECT_LE(r.residual, projected_gradient_objective(A, b, 20000) + 1e-10) << trial;
  }
}

TEST(Nnls, RandomUnderdeterminedMatchesReferences) {
  std::mt19937_64 rng(13);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 3 + trial % 6;  // 3..8
    const int m = 1 + trial % (n - 1);
    const MatX A = random_matrix(m, n, rng);
    const VecX b = random_vector(m, rng);
    const NnlsResult r = solve_nnls(A, b);
    ASSERT_TRUE(r.converged) << trial;
    expect_kkt(A, b, r.x, 1e-9);
    EXPECT_LE(r.residual, brute_force_objective(A, b) + 1e-10) << trial;
    EXPECT_LE((r.x.array() > 0).count(), m);  // a vertex: at most m independent columns
  }
  for (int trial = 0; trial < 10; ++trial) {
    const MatX A = random_matrix(20, 50, rng);
    const VecX b = random_vector(20, rng);
    const NnlsResult r = solve_nnls(A, b);
    ASSERT_TRUE(r.converged) << trial;
    expect_kkt(A, b, r.x, 1e-9);
    EXPECT_LE(r.residual, projected_gradient_objective(A, b, 20000) + 1e-10) << trial;
  }
}

TEST(Nnls, RankDeficientAndBadlyScaled) {
  std::mt19937_64 rng(17);
  for (int trial = 0; trial < 20; ++trial) {
    MatX A = random_matrix(15, 10, rng);
    A.col(3) = A.col(1);                        // duplicate
    A.col(7) = 2.0 * A.col(0) - A.col(5);       // combination
    A.col(9) *= 1e4;                            // poorly scaled column
    const VecX b = random_vector(15, rng);
    const NnlsResult r = solve_nnls(A, b);
    ASSERT_TRUE(r.converged) << trial;
    // Dual tolerance relative to the column scale ‖a_j‖·‖b‖.
    const VecX g = A.transpose() * (b - A * r.x);
    for (int i = 0; i < 10; ++i) {
      const double scale = A.col(i).norm() * b.norm();
      EXPECT_GE(r.x(i), 0.0);
      if (r.x(i) == 0)
        EXPECT_LE(g(i) / scale, 1e-12) << trial << " " << i;
      else
        EXPECT_LE(std::abs(g(i)) / scale, 1e-12) << trial << " " << i;
    }
    EXPECT_LE(r.residual, projected_gradient_objective(A, b, 2000) + 1e-10) << trial;
  }
  // Uniform scaling of A and b: same support, x scaled by sb/sA.
  const MatX A = random_matrix(12, 8, rng);
  const VecX b = random_vector(12, rng);
  const NnlsResult r1 = solve_nnls(A, b);
  const NnlsResult r2 = solve_nnls(1e6 * A, 1e-3 * b);
  ASSERT_TRUE(r1.converged && r2.converged);
  for (int i = 0; i < 8; ++i) {
    EXPECT_EQ(r1.x(i) == 0, r2.x(i) == 0) << i;
    EXPECT_NEAR(r2.x(i), 1e-9 * r1.x(i), 1e-9 * 1e-10 * r1.x.norm()) << i;
  }
}

TEST(Nnls, RightHandSideInConeHasZeroResidual) {
  std::mt19937_64 rng(19);
  for (int trial = 0; trial < 10; ++trial) {
    const bool under = trial % 2 == 1;
    const int m = under ? 10 : 40, n = under ? 30 : 12;
    const MatX A = random_matrix(m, n, rng);
    VecX x0 = VecX::Zero(n);
    for (int j = 0; j < n; j += 3) x0(j) = 0.5 + std::abs(random_vector(1, rng)(0));
    const VecX b = A * x0;
    const NnlsResult r = solve_nnls(A, b);
    ASSERT_TRUE(r.converged);
    EXPECT_LE(r.residual, 1e-12 * b.norm()) << trial;
    if (!under) {
      EXPECT_LE((r.x - x0).lpNorm<Eigen::Infinity>(), 1e-10);
    }
  }
}

TEST(Nnls, ZeroRightHandSideGivesZero) {
  std::mt19937_64 rng(23);
  const MatX A = random_matrix(8, 5, rng);
  const NnlsResult r = solve_nnls(A, VecX::Zero(8));
  EXPECT_TRUE(r.converged);
  EXPECT_EQ(r.iterations, 0);
  EXPECT_EQ(r.x, VecX::Zero(5));
  EXPECT_EQ(r.residual, 0.0);
}

TEST(Nnls, AllGradientsNonPositiveGivesZero) {
  // b in the polar cone of A's columns: x = 0 is optimal and nothing may enter.
  MatX A(2, 3);
  A << 1, 2, 0, 0, 1, 1;
  const VecX b = (VecX(2) << -1, -1).finished();
  const NnlsResult r = solve_nnls(A, b);
  EXPECT_TRUE(r.converged);
  EXPECT_EQ(r.x, VecX::Zero(3));
  EXPECT_NEAR(r.residual, std::sqrt(2.0), 1e-15);
}

TEST(Nnls, IterationCapStopsEarlyWithFeasibleIterate) {
  std::mt19937_64 rng(29);
  const MatX A = random_matrix(30, 6, rng);
  const VecX b = A * VecX::Constant(6, 1.0);
  const NnlsResult r = solve_nnls(A, b, 2);
  EXPECT_FALSE(r.converged);
  EXPECT_EQ(r.iterations, 2);
  EXPECT_GE(r.x.minCoeff(), 0.0);
  EXPECT_LT(r.residual, b.norm());
  EXPECT_EQ((r.x.array() > 0).count(), 2);
  EXPECT_TRUE(solve_nnls(A, b).converged);
}

TEST(Nnls, DegenerateShapes) {
  const NnlsResult none = solve_nnls(MatX(3, 0), VecX::Ones(3));
  EXPECT_TRUE(none.converged);
  EXPECT_EQ(none.x.size(), 0);
  EXPECT_NEAR(none.residual, std::sqrt(3.0), 1e-15);

  MatX A(1, 3);
  A << 2, 1, -1;
  const NnlsResult one = solve_nnls(A, VecX::Constant(1, 4.0));
  EXPECT_TRUE(one.converged);
  EXPECT_NEAR(one.x(0), 2.0, 1e-15);  // largest dual enters and fits exactly
  EXPECT_EQ(one.x(1), 0.0);
  EXPECT_EQ(one.x(2), 0.0);
  EXPECT_NEAR(one.residual, 0.0, 1e-15);
}

}  // namespace
}  // namespace quilt
