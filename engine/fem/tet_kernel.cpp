// Linear tetrahedron kernel (tet_kernel.hpp): rest data, material dispatch, and the element
// energy W·Psi, force −W dFdxᵀ vec(P) and stiffness W dFdxᵀ dPdF dFdx (DESIGN §2).
#include "quilt/engine/fem/tet_kernel.hpp"

#include <cmath>

#include <Eigen/LU>

#include "quilt/engine/fem/corotational.hpp"
#include "quilt/engine/fem/stable_neo_hookean.hpp"
#include "quilt/engine/fem/stvk.hpp"

namespace quilt {

namespace {

// Shape-function gradients: F = Σ_k x_k b_kᵀ with b_k = row k of this 4×3 matrix
// (b_1..b_3 = rows of Dm⁻¹, b_0 = −their sum), so dF_rc/dx_{k,s} = δ_rs B(k, c).
Eigen::Matrix<double, 4, 3> shape_gradients(const Mat3& Dm_inv) {
  Eigen::Matrix<double, 4, 3> B;
  B.bottomRows<3>() = Dm_inv;
  B.row(0) = -Dm_inv.colwise().sum();
  return B;
}

}  // namespace

TetRest compute_tet_rest(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  TetRest rest;
  Mat3 Dm;
  Dm.col(0) = b - a;
  Dm.col(1) = c - a;
  Dm.col(2) = d - a;
  rest.Dm_inv = Dm.inverse();
  // |det| so that a mis-oriented rest tet still has positive mass and energy; F itself does not
  // depend on the rest orientation.
  rest.volume = std::abs(Dm.determinant()) / 6.0;
  return rest;
}

Mat9x12 deformation_gradient_jacobian(const TetRest& rest) {
  const Eigen::Matrix<double, 4, 3> B = shape_gradients(rest.Dm_inv);
  Mat9x12 J = Mat9x12::Zero();
  for (int k = 0; k < 4; ++k)
    for (int col = 0; col < 3; ++col)
      for (int r = 0; r < 3; ++r) J(r + 3 * col, 3 * k + r) = B(k, col);
  return J;
}

StressResult compute_stress(const Material& material, const Mat3& F, unsigned flags) {
  switch (material.model) {
    case MaterialModel::StVK: return stvk_stress(material, F, flags);
    case MaterialModel::Corotational: return corotational_stress(material, F, flags);
    case MaterialModel::NeoHookean: return stable_neo_hookean_stress(material, F, flags);
  }
  return stvk_stress(material, F, flags);
}

ElementResult compute_element(const Material& material, const TetRest& rest, const Vec12& x_e,
                              unsigned flags) {
  ElementResult out;
  const Mat3 F = compute_deformation_gradient(rest, x_e);
  const StressResult s = compute_stress(material, F, flags);
  const double W = rest.volume;
  out.energy = W * s.psi;
  out.clamped = s.clamped;
  out.projected = s.projected;
  out.inverted = F.determinant() <= 0.0;
  // Exploit dFdx's structure (each row of B times I₃) instead of dense 9×12 products:
  // ~750 multiply-adds for the stiffness instead of ~2300.
  const Eigen::Matrix<double, 4, 3> B = shape_gradients(rest.Dm_inv);
  if (flags & kForce) {
    for (int k = 0; k < 4; ++k) out.force.segment<3>(3 * k) = -W * (s.P * B.row(k).transpose());
  }
  if (flags & kStiffness) {
    // T = dPdF · dFdx (9×12), then K = W dFdxᵀ T.
    Mat9x12 T;
    for (int l = 0; l < 4; ++l)
      for (int t = 0; t < 3; ++t)
        T.col(3 * l + t) = B(l, 0) * s.dPdF.col(t) + B(l, 1) * s.dPdF.col(t + 3) +
                           B(l, 2) * s.dPdF.col(t + 6);
    for (int k = 0; k < 4; ++k)
      for (int r = 0; r < 3; ++r)
        out.stiffness.row(3 * k + r) =
            W * (B(k, 0) * T.row(r) + B(k, 1) * T.row(r + 3) + B(k, 2) * T.row(r + 6));
  }
  return out;
}

Mat9 rest_tangent(const Material& material) {
  return compute_stress(material, Mat3::Identity(), kStiffness).dPdF;
}

Vec12 linear_element_force(const Mat9& C0, const TetRest& rest, const Vec12& x_e) {
  const Mat3 E = compute_deformation_gradient(rest, x_e) - Mat3::Identity();
  Mat3 P;
  Eigen::Map<Vec9>(P.data()) = C0 * Eigen::Map<const Vec9>(E.data());
  const Eigen::Matrix<double, 4, 3> B = shape_gradients(rest.Dm_inv);
  Vec12 f;
  for (int k = 0; k < 4; ++k) f.segment<3>(3 * k) = -rest.volume * (P * B.row(k).transpose());
  return f;
}

}  // namespace quilt
