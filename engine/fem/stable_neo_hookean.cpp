// Stable Neo-Hookean energy in singular values (Smith, de Goes, Kim 2018, Eq. 14 with the §3.4
// Lamé matching): I_C = Σσi², J = σ1σ2σ3; invariant under flipping two signs, so it is smooth
// across inversion and needs no clamp.
#include "quilt/engine/fem/stable_neo_hookean.hpp"

#include <cmath>

namespace quilt {
namespace detail {

StableNeoHookeanModel StableNeoHookeanModel::from_lame(double mu_lin, double lambda_lin) {
  StableNeoHookeanModel m;
  m.mu = 4.0 / 3.0 * mu_lin;
  m.lambda = lambda_lin + 5.0 / 6.0 * mu_lin;
  // Rest stress: mu' − mu'/4 + lambda'(1 − alpha) = 0.
  m.alpha = 1.0 + 0.75 * m.mu / m.lambda;
  m.rest_psi = 0.5 * m.lambda * (1.0 - m.alpha) * (1.0 - m.alpha) - 0.5 * m.mu * std::log(4.0);
  return m;
}

SigmaEnergy StableNeoHookeanModel::evaluate(const Vec3& sigma, unsigned flags) const {
  SigmaEnergy e;
  const double ic = sigma.squaredNorm();
  const double J = sigma(0) * sigma(1) * sigma(2);
  const double jm = J - alpha;
  e.psi = 0.5 * mu * (ic - 3.0) + 0.5 * lambda * jm * jm - 0.5 * mu * std::log(ic + 1.0) - rest_psi;
  if (!(flags & (kForce | kStiffness))) return e;
  const Vec3 dJ(sigma(1) * sigma(2), sigma(0) * sigma(2), sigma(0) * sigma(1));
  const double c = mu * (1.0 - 1.0 / (ic + 1.0));
  e.grad = c * sigma + lambda * jm * dJ;
  if (!(flags & kStiffness)) return e;
  const double inv2 = 1.0 / ((ic + 1.0) * (ic + 1.0));
  e.hess = c * Mat3::Identity() + (2.0 * mu * inv2) * sigma * sigma.transpose() +
           lambda * dJ * dJ.transpose();
  // d²J/dσi dσj = σk (i ≠ j).
  e.hess(0, 1) += lambda * jm * sigma(2);
  e.hess(1, 0) += lambda * jm * sigma(2);
  e.hess(0, 2) += lambda * jm * sigma(1);
  e.hess(2, 0) += lambda * jm * sigma(1);
  e.hess(1, 2) += lambda * jm * sigma(0);
  e.hess(2, 1) += lambda * jm * sigma(0);
  e.has_quotients = true;
  for (int p = 0; p < 3; ++p) {
    const int k = 3 - kSigmaPairs[p][0] - kSigmaPairs[p][1];
    // psi_i ∓ psi_j = (σi ∓ σj)(c ∓ lambda'(J − alpha) σk): exact, no division.
    e.q_minus(p) = c - lambda * jm * sigma(k);
    e.q_plus(p) = c + lambda * jm * sigma(k);
  }
  return e;
}

}  // namespace detail

StressResult stable_neo_hookean_stress(const Material& material, const Mat3& F, unsigned flags) {
  const auto model = detail::StableNeoHookeanModel::from_lame(material.mu(), material.lambda());
  return detail::isotropic_stress(model, F, flags);
}

}  // namespace quilt
