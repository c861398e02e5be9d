// Singular-value machinery shared by all isotropic materials: reflection-fixed SVD (Irving et al.
// 2004) and the block-diagonal dP/dF with per-block PSD projection (Teran et al. 2005, §5).
#include "quilt/engine/fem/isotropic.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Eigenvalues>
#include <Eigen/SVD>

namespace quilt::detail {

namespace {

// Relative gap below which the direct difference quotient loses more digits (eps/gap) than
// the symmetric limit formula is off (gap²): the two balance near eps^(1/3) ≈ 6e-6.
constexpr double kQuotientGap = 1e-5;

}  // namespace

SignedSvd signed_svd(const Mat3& F) {
  // Two-sided Jacobi is accurate for small singular values, which is where inversion handling
  // lives; fixed-size, so no heap allocation.
  const Eigen::JacobiSVD<Mat3> svd(F, Eigen::ComputeFullU | Eigen::ComputeFullV);
  SignedSvd out{svd.matrixU(), svd.singularValues(), svd.matrixV()};
  // Eigen returns sigma ≥ 0 sorted descending; make U and V rotations by moving any reflection
  // into the smallest singular value (Irving et al. 2004, §5), so det F < 0 ⇔ sigma_2 < 0.
  if (out.U.determinant() < 0.0) {
    out.U.col(2) = -out.U.col(2);
    out.sigma(2) = -out.sigma(2);
  }
  if (out.V.determinant() < 0.0) {
    out.V.col(2) = -out.V.col(2);
    out.sigma(2) = -out.sigma(2);
  }
  return out;
}

double diff_quotient_fallback(const Vec3& sigma, const Vec3& grad, const Mat3& hess, int i, int j) {
  const double gap = sigma(i) - sigma(j);
  const double scale = std::max(1.0, std::abs(sigma(i)) + std::abs(sigma(j)));
  if (std::abs(gap) > kQuotientGap * scale) return (grad(i) - grad(j)) / gap;
  return 0.5 * (hess(i, i) + hess(j, j)) - hess(i, j);
}

double sum_quotient_fallback(const Vec3& sigma, const Vec3& grad, const Mat3& hess, int i, int j) {
  const double sum = sigma(i) + sigma(j);
  const double scale = std::max(1.0, std::abs(sigma(i)) + std::abs(sigma(j)));
  if (std::abs(sum) > kQuotientGap * scale) return (grad(i) + grad(j)) / sum;
  return 0.5 * (hess(i, i) + hess(j, j)) + hess(i, j);
}

double sum_quotient_guarded(double psi_sum, double sigma_sum, bool* guarded) {
  if (sigma_sum < kSumGuard) {
    if (guarded) *guarded = true;
    sigma_sum = kSumGuard;
  }
  return psi_sum / sigma_sum;
}

StressResult assemble_isotropic(const SignedSvd& svd, const SigmaEnergy& energy, unsigned flags) {
  StressResult out;
  out.psi = energy.psi;
  out.clamped = energy.clamped;
  if (flags & (kForce | kStiffness)) {
    out.P = svd.U * energy.grad.asDiagonal() * svd.V.transpose();
  }
  if (!(flags & kStiffness)) return out;

  Mat3 H = energy.hess;
  Vec3 q_minus = energy.q_minus;
  Vec3 q_plus = energy.q_plus;
  if (!energy.has_quotients) {
    for (int p = 0; p < 3; ++p) {
      const int i = kSigmaPairs[p][0], j = kSigmaPairs[p][1];
      q_minus(p) = diff_quotient_fallback(svd.sigma, energy.grad, H, i, j);
      q_plus(p) = sum_quotient_fallback(svd.sigma, energy.grad, H, i, j);
    }
  }

  if (flags & kProjectPsd) {
    // The blocks are decoupled, so clamping each block's eigenvalues is the exact nearest-PSD
    // projection of dP/dF (Teran 2005). Only a clearly negative eigenvalue counts as "projected":
    // rotation modes are exactly zero at rest and round-off must not raise the flag.
    const Eigen::SelfAdjointEigenSolver<Mat3> eig(H);
    Vec3 lam = eig.eigenvalues();
    const double scale =
        std::max({lam.cwiseAbs().maxCoeff(), q_minus.cwiseAbs().maxCoeff(),
                  q_plus.cwiseAbs().maxCoeff(), 1e-300});
    const double tiny = 1e-12 * scale;
    bool changed = false;
    auto clamp = [&](double& v) {
      if (v < 0.0) {
        if (v < -tiny) changed = true;
        v = 0.0;
      }
    };
    bool hess_changed = false;
    for (int k = 0; k < 3; ++k) {
      if (lam(k) < 0.0) hess_changed = true;
      clamp(lam(k));
    }
    if (hess_changed) H = eig.eigenvectors() * lam.asDiagonal() * eig.eigenvectors().transpose();
    for (int p = 0; p < 3; ++p) {
      clamp(q_minus(p));
      clamp(q_plus(p));
    }
    out.projected = changed;
  }

  // dP/dF in the diagonal frame (vec index of (r, c) is r + 3c): the sigma-Hessian couples the
  // diagonal entries; each pair (i, j) couples F̂_ij and F̂_ji through [[a, b], [b, a]] with
  // a ± b = q_minus / q_plus (eigenvectors (1, 1) and (1, −1)).
  Mat9 A = Mat9::Zero();
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) A(4 * a, 4 * b) = H(a, b);
  for (int p = 0; p < 3; ++p) {
    const int i = kSigmaPairs[p][0], j = kSigmaPairs[p][1];
    const int ij = i + 3 * j, ji = j + 3 * i;
    const double diag = 0.5 * (q_minus(p) + q_plus(p));
    const double off = 0.5 * (q_minus(p) - q_plus(p));
    A(ij, ij) = diag;
    A(ji, ji) = diag;
    A(ij, ji) = off;
    A(ji, ij) = off;
  }
  // Rotate back: vec(U X Vᵀ) = (V ⊗ U) vec(X).
  Mat9 W;
  for (int c = 0; c < 3; ++c)
    for (int l = 0; l < 3; ++l)
      for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 3; ++k) W(r + 3 * c, k + 3 * l) = svd.U(r, k) * svd.V(c, l);
  const Mat9 D = W * A * W.transpose();
  out.dPdF = 0.5 * (D + D.transpose());
  return out;
}

}  // namespace quilt::detail
