// St. Venant–Kirchhoff in singular values, mu/4 Σ(σi²−1)² + lambda/8 (Σσi²−3)², with the C²
// per-stretch extension documented in stvk.hpp (energy, force and Hessian stay consistent).
#include "quilt/engine/fem/stvk.hpp"

namespace quilt {
namespace detail {

ExtendedSquare stvk_extended_square(double s) {
  constexpr double s0 = kStvkExtensionStart;
  constexpr double w = kStvkExtensionWidth;
  const double d = s - s0;
  if (d >= 0.0) return {s * s, 2.0 * s, 2.0, false};
  if (d >= -w) return {s * s + d * d * d / (3.0 * w), 2.0 * s + d * d / w, 2.0 + 2.0 * d / w, true};
  constexpr double st = s0 - w;
  constexpr double u_t = st * st - w * w / 3.0;
  constexpr double du_t = 2.0 * s0 - w;
  return {u_t + du_t * (s - st), du_t, 0.0, true};
}

SigmaEnergy StvkModel::evaluate(const Vec3& sigma, unsigned flags) const {
  SigmaEnergy e;
  ExtendedSquare sq[3];
  Vec3 u, du, ddu;
  for (int k = 0; k < 3; ++k) {
    sq[k] = stvk_extended_square(sigma(k));
    u(k) = sq[k].u;
    du(k) = sq[k].du;
    ddu(k) = sq[k].ddu;
    e.clamped = e.clamped || sq[k].extended;
  }
  const double trace_term = u.sum() - 3.0;
  const Vec3 um1 = u - Vec3::Ones();
  e.psi = 0.25 * mu * um1.squaredNorm() + 0.125 * lambda * trace_term * trace_term;
  if (!(flags & (kForce | kStiffness))) return e;

  // g_i = dPsi/du_i; psi_i = g_i u'_i.
  const Vec3 g = 0.5 * mu * um1 + Vec3::Constant(0.25 * lambda * trace_term);
  e.grad = g.cwiseProduct(du);
  if (!(flags & kStiffness)) return e;

  // d²Psi/du_i du_j = mu/2 δij + lambda/4.
  e.hess = (0.25 * lambda) * du * du.transpose();
  for (int k = 0; k < 3; ++k) e.hess(k, k) += 0.5 * mu * du(k) * du(k) + g(k) * ddu(k);

  e.has_quotients = true;
  const double lambda_term = 0.5 * lambda * trace_term;
  for (int p = 0; p < 3; ++p) {
    const int i = kSigmaPairs[p][0], j = kSigmaPairs[p][1];
    const double si = sigma(i), sj = sigma(j);
    if (!sq[i].extended && !sq[j].extended) {
      // psi_i = mu σi³ − mu σi + lambda/2 (Σu − 3) σi (the third stretch may be extended):
      // the quotients are polynomials.
      e.q_minus(p) = mu * (si * si + si * sj + sj * sj - 1.0) + lambda_term;
      e.q_plus(p) = mu * (si * si - si * sj + sj * sj - 1.0) + lambda_term;
    } else {
      e.q_minus(p) = diff_quotient_fallback(sigma, e.grad, e.hess, i, j);
      // The extension is not invariant under flipping two signs, so there is a true kink at
      // σi + σj = 0 (only reachable with σj ≤ −0.5, deep inversion): guard, don't take a limit.
      e.q_plus(p) = sum_quotient_guarded(e.grad(i) + e.grad(j), si + sj, &e.clamped);
    }
  }
  return e;
}

}  // namespace detail

namespace detail {

bool stvk_direct_applies(const Mat3& F) {
  // Every singular value at or above the extension's start ⇔ FᵀF − s0²I is positive definite
  // (Sylvester: its leading minors) and det F > 0. A few dozen flops against the SVD's ~1 µs.
  if (!(F.determinant() > 0.0)) return false;
  Mat3 M = F.transpose() * F;
  M.diagonal().array() -= kStvkExtensionStart * kStvkExtensionStart;
  return M(0, 0) > 0.0 && M(0, 0) * M(1, 1) - M(0, 1) * M(0, 1) > 0.0 && M.determinant() > 0.0;
}

StressResult stvk_direct(double mu, double lambda, const Mat3& F, unsigned flags) {
  // Plain StVK in F: the SVD form's energy wherever no stretch is extended, so the two agree
  // to round-off there (tests/unit/engine/fem/stvk_direct_test.cpp).
  StressResult out;
  const Mat3 E = 0.5 * (F.transpose() * F - Mat3::Identity());
  const double trE = E.trace();
  out.psi = mu * E.squaredNorm() + 0.5 * lambda * trE * trE;
  if (!(flags & (kForce | kStiffness))) return out;
  Mat3 S = 2.0 * mu * E;
  S.diagonal().array() += lambda * trE;
  out.P = F * S;
  if (!(flags & kStiffness)) return out;
  // d vec(P)/d vec(F), index r + 3c: δ_ik S_lj + μ F_il F_kj + μ (FFᵀ)_ik δ_lj + λ F_ij F_kl.
  const Mat3 B = F * F.transpose();
  for (int l = 0; l < 3; ++l)
    for (int k = 0; k < 3; ++k) {
      const int col = k + 3 * l;
      for (int j = 0; j < 3; ++j)
        for (int i = 0; i < 3; ++i) {
          double v = mu * F(i, l) * F(k, j) + lambda * F(i, j) * F(k, l);
          if (i == k) v += S(l, j);
          if (l == j) v += mu * B(i, k);
          out.dPdF(i + 3 * j, col) = v;
        }
    }
  return out;
}

}  // namespace detail

StressResult stvk_stress(const Material& material, const Mat3& F, unsigned flags) {
  // The PSD projection needs the singular values anyway; everything else skips the SVD when no
  // stretch is near the extension (the common case: ~all elements of a body in motion).
  if (!(flags & kProjectPsd) && detail::stvk_direct_applies(F))
    return detail::stvk_direct(material.mu(), material.lambda(), F, flags);
  const detail::StvkModel model{material.mu(), material.lambda()};
  return detail::isotropic_stress(model, F, flags);
}

}  // namespace quilt
