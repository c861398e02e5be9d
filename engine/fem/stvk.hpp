// St. Venant–Kirchhoff, Psi = mu‖E‖² + lambda/2 tr(E)², E = (FᵀF − I)/2, made invertible by a
// C² extension of each squared singular value below a threshold (Irving 2004 / Teran 2005 idea).
#pragma once
#include "quilt/engine/fem/isotropic.hpp"

namespace quilt {
namespace detail {

/// Below this principal stretch the energy is extended. StVK's stiffness along one stretch,
/// (mu + lambda/2)(3 sigma² − 1) in uniaxial strain, vanishes at 1/√3 ≈ 0.577 and its restoring
/// force then falls to zero at sigma = 0; 0.6 hands over to the extension just before that.
inline constexpr double kStvkExtensionStart = 0.6;
/// Width of the cubic blend between sigma² and the linear tail (keeps Psi C² in sigma).
inline constexpr double kStvkExtensionWidth = 0.1;

/// The extended squared stretch u(s) and its first two derivatives. With d = s − s0
/// (s0 = kStvkExtensionStart, w = kStvkExtensionWidth):
///   d ≥ 0:        u = s²                               (plain StVK)
///   −w ≤ d < 0:   u = s² + d³/(3w)                     (u'' falls linearly from 2 to 0)
///   d < −w:       u = u(s0−w) + (2 s0 − w)(s − s0 + w) (linear tail, u' = 2 s0 − w > 0)
/// Psi(u1, u2, u3) = mu/4 Σ (u_i − 1)² + lambda/8 (Σ u_i − 3)² is plain StVK for u_i = s_i².
/// u is C² and strictly increasing, so as a stretch goes to zero and negative (inversion) u
/// keeps falling below 1 and the restoring force psi_i = g_i u'_i grows instead of vanishing.
struct ExtendedSquare {
  double u, du, ddu;
  bool extended;
};
ExtendedSquare stvk_extended_square(double s);

struct StvkModel {
  double mu = 0.0, lambda = 0.0;
  SigmaEnergy evaluate(const Vec3& sigma, unsigned flags) const;
};

/// True when every singular value of F is at least kStvkExtensionStart and det F > 0: there the
/// extended energy is plain StVK and stvk_direct gives it without an SVD.
bool stvk_direct_applies(const Mat3& F);
/// Plain StVK from F (E = (FᵀF − I)/2): psi, P = F(2μE + λ tr E I), and the exact dP/dF (not
/// PSD-projected).
StressResult stvk_direct(double mu, double lambda, const Mat3& F, unsigned flags);

}  // namespace detail

/// Through stvk_direct where it applies and no PSD projection is asked for, else the SVD form.
StressResult stvk_stress(const Material& material, const Mat3& F, unsigned flags);

}  // namespace quilt
