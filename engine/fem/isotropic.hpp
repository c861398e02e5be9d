// Generic isotropic hyperelasticity on singular values: reflection-fixed SVD (Irving, Teran,
// Fedkiw 2004), P = U diag(dPsi/dsigma) Vᵀ, and dP/dF from its diagonal-space blocks with the
// optional PSD projection of Teran, Sifakis, Irving, Fedkiw 2005 (Robust quasistatic FEM, §5).
#pragma once
#include "quilt/engine/fem/tet_kernel.hpp"

namespace quilt::detail {

/// F = U diag(sigma) Vᵀ with U, V proper rotations; sigma sorted by magnitude, descending, and
/// only the smallest may be negative (exactly when det F < 0).
struct SignedSvd {
  Mat3 U;
  Vec3 sigma;
  Mat3 V;
};

SignedSvd signed_svd(const Mat3& F);

/// The three index pairs (i, j) of the 2×2 blocks, in the order used by SigmaEnergy.
inline constexpr int kSigmaPairs[3][2] = {{0, 1}, {0, 2}, {1, 2}};

/// What a model supplies at one sigma: Psi, its gradient psi_i = dPsi/dsigma_i and Hessian,
/// and (optionally) the two quotients of every pair p = (i, j) of kSigmaPairs:
///   q_minus[p] = (psi_i − psi_j) / (sigma_i − sigma_j)   (eigenvalue of the "stretch" twin mode)
///   q_plus[p]  = (psi_i + psi_j) / (sigma_i + sigma_j)   (eigenvalue of the rotation-like mode)
/// A model that knows them in closed form sets has_quotients (exact also at equal sigmas);
/// otherwise the engine uses diff_/sum_quotient_fallback.
struct SigmaEnergy {
  double psi = 0.0;
  Vec3 grad = Vec3::Zero();
  Mat3 hess = Mat3::Zero();
  Vec3 q_minus = Vec3::Zero();
  Vec3 q_plus = Vec3::Zero();
  bool has_quotients = false;
  bool clamped = false;  ///< an invertibility treatment changed the energy (e.g. StVK extension)
};

/// (psi_i − psi_j)/(sigma_i − sigma_j); near sigma_i = sigma_j the symmetric limit
/// ½(H_ii + H_jj) − H_ij, which is second-order accurate in the gap for a symmetric Psi.
double diff_quotient_fallback(const Vec3& sigma, const Vec3& grad, const Mat3& hess, int i, int j);

/// (psi_i + psi_j)/(sigma_i + sigma_j); near sigma_i = −sigma_j the limit ½(H_ii + H_jj) + H_ij.
/// The limit is only right for energies smooth across sigma_i + sigma_j = 0 (invariant under
/// flipping the sign of two singular values, e.g. functions of I_C and J); models that are not
/// (corotational, extended StVK) must use sum_quotient_guarded instead.
double sum_quotient_fallback(const Vec3& sigma, const Vec3& grad, const Mat3& hess, int i, int j);

/// (psi_i + psi_j)/(sigma_i + sigma_j) with the denominator kept ≥ kSumGuard (the reflection-
/// fixed SVD gives sigma_i + sigma_j ≥ 0). Sets *guarded when the guard was active: there the
/// energy has a genuine kink (the polar rotation jumps) and the quotient is unbounded.
inline constexpr double kSumGuard = 1e-6;
double sum_quotient_guarded(double psi_sum, double sigma_sum, bool* guarded);

/// P and dP/dF (projected to PSD when flags has kProjectPsd) from the model's sigma response.
StressResult assemble_isotropic(const SignedSvd& svd, const SigmaEnergy& energy, unsigned flags);

/// Model concept: `SigmaEnergy evaluate(const Vec3& sigma, unsigned flags) const`, filling at
/// least psi, grad when flags asks for force or stiffness, hess (and quotients) for stiffness.
template <class Model>
StressResult isotropic_stress(const Model& model, const Mat3& F, unsigned flags) {
  const SignedSvd svd = signed_svd(F);
  const SigmaEnergy energy = model.evaluate(svd.sigma, flags);
  return assemble_isotropic(svd, energy, flags);
}

}  // namespace quilt::detail
