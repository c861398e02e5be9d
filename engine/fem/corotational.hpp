// Linear corotational elasticity, Psi = mu‖F − R‖² + lambda/2 tr(RᵀF − I)², R the rotation of
// the reflection-fixed polar decomposition; in singular values mu Σ(σi−1)² + lambda/2 (Σσi−3)².
#pragma once
#include "quilt/engine/fem/isotropic.hpp"

namespace quilt {
namespace detail {

struct CorotationalModel {
  double mu = 0.0, lambda = 0.0;
  SigmaEnergy evaluate(const Vec3& sigma, unsigned flags) const;
};

}  // namespace detail

StressResult corotational_stress(const Material& material, const Mat3& F, unsigned flags);

}  // namespace quilt
