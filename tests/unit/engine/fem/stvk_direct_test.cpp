// The SVD-free StVK path (issue 15): where every stretch is at or above the extension's start
// and det F > 0 it must be the SVD form's energy, stress and stress derivative to round-off,
// its dP/dF must match central differences of P, and it must refuse every F it is not valid for
// (a stretch below 0.6, an inversion), where the extension differs from plain StVK.
#include <gtest/gtest.h>

#include <random>

#include <Eigen/Geometry>

#include "quilt/engine/fem/isotropic.hpp"
#include "quilt/engine/fem/stvk.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"

namespace quilt {
namespace {

constexpr double kMu = 3.7e5, kLambda = 8.6e5;

Mat3 random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  q.normalize();
  return q.toRotationMatrix();
}

Mat3 with_stretches(const Vec3& s, std::mt19937& rng) {
  return random_rotation(rng) * s.asDiagonal() * random_rotation(rng).transpose();
}

StressResult svd_form(const Mat3& F) {
  return detail::isotropic_stress(detail::StvkModel{kMu, kLambda}, F, kEnergy | kForce | kStiffness);
}

TEST(StvkDirect, EqualsTheSvdFormWhereNoStretchIsExtended) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> stretch(0.61, 1.8);
  for (int trial = 0; trial < 200; ++trial) {
    const Mat3 F = with_stretches(Vec3(stretch(rng), stretch(rng), stretch(rng)), rng);
    ASSERT_TRUE(detail::stvk_direct_applies(F));
    const StressResult a = detail::stvk_direct(kMu, kLambda, F, kEnergy | kForce | kStiffness);
    const StressResult b = svd_form(F);
    EXPECT_FALSE(b.clamped);
    EXPECT_NEAR(a.psi, b.psi, 1e-11 * std::abs(b.psi) + 1e-6);
    EXPECT_LT((a.P - b.P).norm(), 1e-10 * b.P.norm() + 1e-4);
    EXPECT_LT((a.dPdF - b.dPdF).norm(), 1e-9 * b.dPdF.norm());
  }
}

TEST(StvkDirect, StressDerivativeMatchesCentralDifferences) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> stretch(0.7, 1.5);
  for (int trial = 0; trial < 20; ++trial) {
    const Mat3 F = with_stretches(Vec3(stretch(rng), stretch(rng), stretch(rng)), rng);
    const StressResult s = detail::stvk_direct(kMu, kLambda, F, kEnergy | kForce | kStiffness);
    const double h = 1e-6;
    for (int c = 0; c < 9; ++c) {
      Mat3 Fp = F, Fm = F;
      Fp.data()[c] += h;
      Fm.data()[c] -= h;
      const Mat3 dP = (detail::stvk_direct(kMu, kLambda, Fp, kForce).P - detail::stvk_direct(kMu, kLambda, Fm, kForce).P) / (2 * h);
      EXPECT_LT((Eigen::Map<const Vec9>(dP.data()) - s.dPdF.col(c)).norm(), 1e-6 * s.dPdF.norm()) << "column " << c;
      // And P is the energy's gradient.
      const double dpsi = (detail::stvk_direct(kMu, kLambda, Fp, kEnergy).psi - detail::stvk_direct(kMu, kLambda, Fm, kEnergy).psi) / (2 * h);
      EXPECT_NEAR(dpsi, s.P.data()[c], 1e-6 * s.P.norm());
    }
  }
}

TEST(StvkDirect, RefusesStretchesBelowTheExtensionAndInversions) {
  std::mt19937 rng(3);
  EXPECT_FALSE(detail::stvk_direct_applies(with_stretches(Vec3(1.0, 1.0, 0.59), rng)));
  EXPECT_FALSE(detail::stvk_direct_applies(with_stretches(Vec3(0.3, 1.2, 1.1), rng)));
  EXPECT_FALSE(detail::stvk_direct_applies(with_stretches(Vec3(1.0, 1.0, 1.0), rng) * Vec3(1, 1, -1).asDiagonal()));
  EXPECT_FALSE(detail::stvk_direct_applies(Mat3::Zero()));
  EXPECT_TRUE(detail::stvk_direct_applies(with_stretches(Vec3(1.0, 1.0, 0.61), rng)));
  // Through compute_stress: an extended stretch still takes the SVD form and says so.
  Material m;
  m.model = MaterialModel::StVK;
  const StressResult s = compute_stress(m, with_stretches(Vec3(1.0, 1.0, 0.5), rng), kEnergy | kForce | kStiffness);
  EXPECT_TRUE(s.clamped);
}

}  // namespace
}  // namespace quilt
