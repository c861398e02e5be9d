// Linear tetrahedron element kernel: deformation gradient, element energy, force and
// stiffness for any material (DESIGN §2 conventions: f = -dPsi/dx, K = -df/dx).
//
// Element vertex order a, b, c, d; x_e = [x_a; x_b; x_c; x_d] (12).
// F = Ds * Dm^{-1}, Ds = [x_b - x_a, x_c - x_a, x_d - x_a]; F is linear in x_e: vec(F) = dFdx x_e
// with vec() column-major. Energy W·Psi(F), force -W·dFdxᵀ vec(P), stiffness W·dFdxᵀ dPdF dFdx.
#pragma once
#include <array>

#include <Eigen/Geometry>  // cross() in signed_tet_volume

#include "quilt/components/material.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

/// Rest quantities of one tet, computed once: 80 bytes. The kernel reads dFdx's structure
/// from Dm_inv; storing the dense 9 × 12 as well made a tet's rest data 944 bytes, 95 MB on
/// armadillo_101k for each assembly that holds its tets (the body's, its domains', its groups').
struct TetRest {
  Mat3 Dm_inv;            ///< inverse rest edge matrix
  double volume = 0.0;    ///< rest volume W, m³ (positive for a positively oriented tet)
};

/// dFdx, with vec(F) = dFdx * x_e, formed from Dm_inv (for checks and derivations; the kernel
/// never forms it).
Mat9x12 deformation_gradient_jacobian(const TetRest& rest);

/// Rest data from the four rest positions. Precondition: non-degenerate tet.
TetRest compute_tet_rest(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d);

/// Signed volume (b-a)·((c-a)×(d-a))/6.
inline double signed_tet_volume(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  return (b - a).dot((c - a).cross(d - a)) / 6.0;
}

/// Deformation gradient from deformed element positions.
inline Mat3 compute_deformation_gradient(const TetRest& rest, const Vec12& x_e) {
  Mat3 Ds;
  Ds.col(0) = x_e.segment<3>(3) - x_e.segment<3>(0);
  Ds.col(1) = x_e.segment<3>(6) - x_e.segment<3>(0);
  Ds.col(2) = x_e.segment<3>(9) - x_e.segment<3>(0);
  return Ds * rest.Dm_inv;
}

/// What an evaluation should produce.
enum EvalFlags : unsigned {
  kEnergy = 1u,
  kForce = 2u,
  kStiffness = 4u,
  kProjectPsd = 8u,  ///< project dP/dF to PSD (per Teran 2005 eigen-blocks) before assembly
  kAll = kEnergy | kForce | kStiffness | kProjectPsd,
};

/// Constitutive response at one deformation gradient.
struct StressResult {
  double psi = 0.0;  ///< energy density, J/m³
  Mat3 P = Mat3::Zero();  ///< first Piola–Kirchhoff stress, Pa
  Mat9 dPdF = Mat9::Zero();  ///< d vec(P) / d vec(F) (column-major vec)
  bool clamped = false;    ///< an invertibility treatment changed the energy (StVK extension)
  bool projected = false;  ///< the PSD projection changed dP/dF (routine under compression)
};

/// Energy density, stress and stress derivative of `material` at F. Handles inverted F
/// (det F <= 0) for every model.
StressResult compute_stress(const Material& material, const Mat3& F, unsigned flags);

/// One element's contribution.
struct ElementResult {
  double energy = 0.0;          ///< J
  Vec12 force = Vec12::Zero();  ///< N, = -dE/dx_e
  Mat12 stiffness = Mat12::Zero();  ///< N/m, = -d force/dx_e (PSD when kProjectPsd)
  bool clamped = false;    ///< see StressResult
  bool projected = false;
  bool inverted = false;   ///< det F ≤ 0
};

ElementResult compute_element(const Material& material, const TetRest& rest, const Vec12& x_e,
                              unsigned flags);

/// dvec(P)/dvec(F) at the rest state F = I: the material's linear elasticity tensor, which every
/// model here shares for the same E and ν (P(I) = 0, Ψ(I) = 0).
Mat9 rest_tangent(const Material& material);

/// The element force of the material linearised at rest, −W dFdxᵀ C₀ vec(F − I) = −K_e(rest)(x_e − X_e)
/// for any x_e (F is linear in x_e): what the cubature's exact linear part takes out of an element.
Vec12 linear_element_force(const Mat9& C0, const TetRest& rest, const Vec12& x_e);

}  // namespace quilt
