// FemModel: a body's shared, immutable FEM data (element rest data, pattern) plus masses and
// Rayleigh damping. Baked once at load.
#pragma once
#include <memory>

#include "quilt/engine/fem/fem_assembly.hpp"

namespace quilt {

struct RayleighDamping {
  double alpha = 0.0;  ///< mass-proportional, 1/s      (D = αM + βK)
  double beta = 0.0;   ///< stiffness-proportional, s
};

struct FemModel {
  std::shared_ptr<const FemAssembly> assembly;
  VecX vertex_mass;          ///< (n) lumped, kg
  double total_mass = 0.0;   ///< kg
  RayleighDamping damping;
};

}  // namespace quilt
