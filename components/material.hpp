// Material: constitutive model and its parameters for one body.
#pragma once
#include <string_view>

namespace quilt {

enum class MaterialModel {
  StVK,          ///< St. Venant–Kirchhoff (the paper's), invertible (Irving 2004 / Teran 2005)
  Corotational,  ///< linear corotational: linear elasticity in the element's rotated frame
  NeoHookean,    ///< stable Neo-Hookean (Smith, de Goes, Kim 2018)
};

struct Material {
  MaterialModel model = MaterialModel::StVK;
  double youngs_modulus = 1e6;  ///< Pa
  double poisson_ratio = 0.3;   ///< dimensionless, in (-1, 0.5)
  double density = 1000.0;      ///< kg/m³

  /// Lamé parameters, Pa.
  double mu() const { return youngs_modulus / (2.0 * (1.0 + poisson_ratio)); }
  double lambda() const {
    return youngs_modulus * poisson_ratio / ((1.0 + poisson_ratio) * (1.0 - 2.0 * poisson_ratio));
  }
};

inline std::string_view to_string(MaterialModel m) {
  switch (m) {
    case MaterialModel::StVK: return "stvk";
    case MaterialModel::Corotational: return "corotational";
    case MaterialModel::NeoHookean: return "neohookean";
  }
  return "?";
}

}  // namespace quilt
