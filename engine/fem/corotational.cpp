// Linear corotational material in singular values: mu Σ(σi−1)² + lambda/2 (Σσi − 3)²
// (e.g. Müller & Gross 2004; invertible form as in Irving 2004, reflection in the smallest σ).
#include "quilt/engine/fem/corotational.hpp"

namespace quilt {
namespace detail {

SigmaEnergy CorotationalModel::evaluate(const Vec3& sigma, unsigned flags) const {
  SigmaEnergy e;
  const Vec3 sm1 = sigma - Vec3::Ones();
  const double tr = sm1.sum();  // tr(RᵀF − I)
  e.psi = mu * sm1.squaredNorm() + 0.5 * lambda * tr * tr;
  if (!(flags & (kForce | kStiffness))) return e;
  e.grad = 2.0 * mu * sm1 + Vec3::Constant(lambda * tr);
  if (!(flags & kStiffness)) return e;
  e.hess = Mat3::Constant(lambda) + 2.0 * mu * Mat3::Identity();
  e.has_quotients = true;
  for (int p = 0; p < 3; ++p) {
    const int i = kSigmaPairs[p][0], j = kSigmaPairs[p][1];
    e.q_minus(p) = 2.0 * mu;
    // (psi_i + psi_j)/(σi + σj) = 2mu + (2 lambda tr − 4mu)/(σi + σj): the polar rotation is
    // discontinuous at σi + σj = 0, so the quotient is unbounded there; guard it.
    const double s = sigma(i) + sigma(j);
    e.q_plus(p) = 2.0 * mu + sum_quotient_guarded(2.0 * lambda * tr - 4.0 * mu, s, &e.clamped);
  }
  return e;
}

}  // namespace detail

StressResult corotational_stress(const Material& material, const Mat3& F, unsigned flags) {
  const detail::CorotationalModel model{material.mu(), material.lambda()};
  return detail::isotropic_stress(model, F, flags);
}

}  // namespace quilt
