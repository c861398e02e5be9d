// Stable Neo-Hookean (Smith, de Goes, Kim 2018, "Stable Neo-Hookean Flesh Simulation"):
// Psi = mu'/2 (I_C − 3) + lambda'/2 (J − alpha)² − mu'/2 log(I_C + 1); smooth for inverted F.
#pragma once
#include "quilt/engine/fem/isotropic.hpp"

namespace quilt {
namespace detail {

/// Parameters of the energy from the linear-elastic Lamé parameters (mu, lambda): the paper's
/// §3.4 matching, mu' = 4/3 mu, lambda' = lambda + 5/6 mu, and alpha = 1 + 3 mu'/(4 lambda')
/// (= 1 + mu/lambda'), which makes P(I) = 0 and the small-strain response 2 mu ε + lambda tr ε I.
struct StableNeoHookeanModel {
  double mu = 0.0, lambda = 0.0, alpha = 1.0;  ///< the primed (energy) parameters
  /// Ψ at rest, λ'(1 − α)²/2 − μ' log 4 / 2, subtracted so that the rest state holds no energy
  /// (the paper's Ψ has this constant; the energy checks compare energies with 0 and bound
  /// kinetic energy by the most the body has held, which a negative rest energy broke).
  double rest_psi = 0.0;
  static StableNeoHookeanModel from_lame(double mu_lin, double lambda_lin);
  SigmaEnergy evaluate(const Vec3& sigma, unsigned flags) const;
};

}  // namespace detail

StressResult stable_neo_hookean_stress(const Material& material, const Mat3& F, unsigned flags);

}  // namespace quilt
