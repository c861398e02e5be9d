// Material and tet-kernel checks for StVK, corotational and stable Neo-Hookean: finite
// differences of energy/stress/stiffness, PSD projection, invariance, small strain, patch test.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include "quilt/engine/fem/isotropic.hpp"
#include "quilt/engine/fem/stable_neo_hookean.hpp"
#include "quilt/engine/fem/stvk.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

Material make_material(MaterialModel model, double nu = 0.3) {
  Material m;
  m.model = model;
  m.youngs_modulus = 1e6;
  m.poisson_ratio = nu;
  return m;
}

Mat3 random_rotation(std::mt19937& rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Eigen::Quaterniond q(n(rng), n(rng), n(rng), n(rng));
  q.normalize();
  return q.toRotationMatrix();
}

Mat3 from_sigma(const Vec3& s, std::mt19937& rng) {
  return random_rotation(rng) * s.asDiagonal() * random_rotation(rng).transpose();
}

// Singular values exercising the hard regimes: generic, inverted (one negative), equal pairs
// (also equal and inverted, equal inside StVK's extension), one σ ≈ 0, StVK blend and tail.
// σ2 + σ3 ≈ 0 (a genuine kink of corotational and extended StVK) is avoided on purpose.
std::vector<Vec3> sigma_cases() {
  return {Vec3(1.3, 1.0, 0.8),   Vec3(1.5, 0.9, 0.7),   Vec3(2.0, 1.5, 1.2),
          Vec3(1.2, 0.9, -0.5),  Vec3(1.1, 0.8, -0.2),  Vec3(1.0, 0.9, -0.7),
          Vec3(1.1, 1.1, 0.9),   Vec3(1.2, 0.8, 0.8),   Vec3(0.9, 0.9, 0.9),
          Vec3(1.2, 1.2, -0.3),  Vec3(1.0, 0.45, 0.45), Vec3(1.1, 0.9, 1e-4),
          Vec3(1.0, 0.8, -1e-4), Vec3(1.05, 0.95, 1e-7), Vec3(1.0, 0.55, 0.3),
          Vec3(0.58, 1.0, 1.0),  Vec3(0.3, 0.35, 0.4),  Vec3(1.0, 1.0 + 1e-9, 0.7)};
}

// A set of deformation gradients: the cases above with random rotations, plus random matrices
// (half reflected), skipping those near the σ2 + σ3 = 0 ridge.
std::vector<Mat3> test_gradients(unsigned seed) {
  std::mt19937 rng(seed);
  std::vector<Mat3> out;
  for (const Vec3& s : sigma_cases()) out.push_back(from_sigma(s, rng));
  std::normal_distribution<double> n(0.0, 0.35);
  while (out.size() < sigma_cases().size() + 12) {
    Mat3 F = Mat3::Identity();
    for (int i = 0; i < 9; ++i) F(i) += n(rng);
    if (out.size() % 2) F.col(0) = -F.col(0);
    const auto svd = detail::signed_svd(F);
    if (svd.sigma(1) + svd.sigma(2) < 0.05) continue;
    out.push_back(F);
  }
  return out;
}

std::string describe(const Mat3& F) {
  const auto svd = detail::signed_svd(F);
  return "sigma = (" + std::to_string(svd.sigma(0)) + ", " + std::to_string(svd.sigma(1)) + ", " +
         std::to_string(svd.sigma(2)) + ")";
}

// Rest tet of size ~L, well shaped but not symmetric.
std::array<Vec3, 4> rest_tet(std::mt19937& rng, double L = 0.1) {
  std::uniform_real_distribution<double> u(-0.15, 0.15);
  std::array<Vec3, 4> X = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1)};
  for (auto& x : X) x = L * (x + Vec3(u(rng), u(rng), u(rng)));
  return X;
}

Vec12 deform(const std::array<Vec3, 4>& X, const Mat3& A, const Vec3& b) {
  Vec12 x;
  for (int k = 0; k < 4; ++k) x.segment<3>(3 * k) = A * X[k] + b;
  return x;
}

// ---- closed forms in F, written independently of the σ-space code ----------------------
Mat3 cofactor(const Mat3& F) {
  Mat3 C;
  C.col(0) = F.col(1).cross(F.col(2));
  C.col(1) = F.col(2).cross(F.col(0));
  C.col(2) = F.col(0).cross(F.col(1));
  return C;
}

// Rotation of the polar decomposition for det F > 0: R = F (FᵀF)^{-1/2}.
Mat3 polar_rotation(const Mat3& F) {
  const Eigen::SelfAdjointEigenSolver<Mat3> es(F.transpose() * F);
  const Mat3 S_inv = es.eigenvectors() * es.eigenvalues().cwiseSqrt().cwiseInverse().asDiagonal() *
                     es.eigenvectors().transpose();
  return F * S_inv;
}

struct Closed {
  double psi;
  Mat3 P;
};

Closed closed_form(const Material& m, const Mat3& F) {
  const double mu = m.mu(), la = m.lambda();
  switch (m.model) {
    case MaterialModel::StVK: {
      const Mat3 E = 0.5 * (F.transpose() * F - Mat3::Identity());
      return {mu * E.squaredNorm() + 0.5 * la * E.trace() * E.trace(),
              F * (2.0 * mu * E + la * E.trace() * Mat3::Identity())};
    }
    case MaterialModel::Corotational: {
      const Mat3 R = polar_rotation(F);
      const double t = (R.transpose() * F - Mat3::Identity()).trace();
      return {mu * (F - R).squaredNorm() + 0.5 * la * t * t, 2.0 * mu * (F - R) + la * t * R};
    }
    case MaterialModel::NeoHookean: {
      // Smith et al. 2018 §3.4: mu' = 4/3 mu, lambda' = lambda + 5/6 mu, alpha = 1 + mu/lambda'.
      const double mp = 4.0 / 3.0 * mu, lp = la + 5.0 / 6.0 * mu, alpha = 1.0 + mu / lp;
      const double ic = F.squaredNorm(), J = F.determinant();
      // Shifted by its rest value so that Ψ(I) = 0 (a constant: stress and stiffness unchanged).
      const double rest = 0.5 * lp * (1 - alpha) * (1 - alpha) - 0.5 * mp * std::log(4.0);
      return {0.5 * mp * (ic - 3) + 0.5 * lp * (J - alpha) * (J - alpha) - 0.5 * mp * std::log(ic + 1) - rest,
              mp * (1.0 - 1.0 / (ic + 1.0)) * F + lp * (J - alpha) * cofactor(F)};
    }
  }
  return {};
}

Mat3 linear_elastic_P(const Material& m, const Mat3& eps_grad) {
  const Mat3 eps = 0.5 * (eps_grad + eps_grad.transpose());
  return 2.0 * m.mu() * eps + m.lambda() * eps.trace() * Mat3::Identity();
}

double min_eigenvalue(const Mat12& K) {
  return Eigen::SelfAdjointEigenSolver<Mat12>(K, Eigen::EigenvaluesOnly).eigenvalues().minCoeff();
}

class MaterialTest : public ::testing::TestWithParam<MaterialModel> {
 protected:
  std::vector<Material> materials() const {
    return {make_material(GetParam(), 0.3), make_material(GetParam(), 0.45)};
  }
};

// ---- constitutive level ------------------------------------------------------------------

TEST_P(MaterialTest, StressIsEnergyGradient) {
  for (const Material& m : materials())
    for (const Mat3& F : test_gradients(1)) {
      const StressResult s = compute_stress(m, F, kEnergy | kForce);
      const double h = 1e-6 * F.norm();
      Mat3 P_fd;
      for (int i = 0; i < 9; ++i) {
        Mat3 Fp = F, Fm = F;
        Fp(i) += h;
        Fm(i) -= h;
        P_fd(i) = (compute_stress(m, Fp, kEnergy).psi - compute_stress(m, Fm, kEnergy).psi) / (2 * h);
      }
      EXPECT_LE((s.P - P_fd).norm(), 1e-6 * s.P.norm() + 1e-7 * (m.mu() + m.lambda()))
          << to_string(m.model) << " nu=" << m.poisson_ratio << " " << describe(F);
    }
}

TEST_P(MaterialTest, StressDerivativeMatchesFiniteDifferences) {
  for (const Material& m : materials())
    for (const Mat3& F : test_gradients(2)) {
      const StressResult s = compute_stress(m, F, kForce | kStiffness);
      const double h = 1e-6 * F.norm();
      Mat9 D_fd;
      for (int i = 0; i < 9; ++i) {
        Mat3 Fp = F, Fm = F;
        Fp(i) += h;
        Fm(i) -= h;
        const Mat3 dP = (compute_stress(m, Fp, kForce).P - compute_stress(m, Fm, kForce).P) / (2 * h);
        D_fd.col(i) = Eigen::Map<const Vec9>(dP.data());
      }
      EXPECT_LE((s.dPdF - D_fd).norm(), 1e-6 * s.dPdF.norm())
          << to_string(m.model) << " nu=" << m.poisson_ratio << " " << describe(F);
      EXPECT_LE((s.dPdF - s.dPdF.transpose()).norm(), 1e-12 * s.dPdF.norm());
    }
}

TEST_P(MaterialTest, MatchesClosedFormInF) {
  // Independent formulas in F (no SVD). StVK: only outside its extension (all σ ≥ 0.6);
  // corotational: det F > 0 (the closed-form polar rotation); SNH: everywhere, inverted too.
  for (const Material& m : materials())
    for (const Mat3& F : test_gradients(3)) {
      const auto svd = detail::signed_svd(F);
      if (m.model == MaterialModel::StVK && svd.sigma.minCoeff() < detail::kStvkExtensionStart) continue;
      if (m.model == MaterialModel::Corotational && svd.sigma(2) <= 1e-3) continue;
      const StressResult s = compute_stress(m, F, kEnergy | kForce);
      const Closed c = closed_form(m, F);
      EXPECT_NEAR(s.psi, c.psi, 1e-10 * (std::abs(c.psi) + m.mu())) << describe(F);
      EXPECT_LE((s.P - c.P).norm(), 1e-10 * (c.P.norm() + m.mu())) << describe(F);
    }
}

TEST_P(MaterialTest, RestStateIsStressFree) {
  for (const Material& m : materials()) {
    const StressResult s = compute_stress(m, Mat3::Identity(), kAll);
    EXPECT_LE(s.P.norm(), 1e-12 * m.mu());
    EXPECT_FALSE(s.clamped);
    EXPECT_NEAR(s.psi, 0.0, 1e-12 * m.mu()) << "every material holds no energy at rest";
  }
}

TEST_P(MaterialTest, SmallStrainIsLinearElasticity) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const Material& m : materials())
    for (int trial = 0; trial < 5; ++trial) {
      Mat3 G;
      for (int i = 0; i < 9; ++i) G(i) = u(rng);
      double err[2];
      const double eps[2] = {1e-3, 1e-4};
      for (int e = 0; e < 2; ++e) {
        const Mat3 P = compute_stress(m, Mat3::Identity() + eps[e] * G, kForce).P;
        const Mat3 P_lin = linear_elastic_P(m, eps[e] * G);
        err[e] = (P - P_lin).norm() / P_lin.norm();
      }
      EXPECT_LT(err[1], 2e-3) << to_string(m.model);
      // O(ε²) absolute error: the relative error shrinks ~10× per decade of ε.
      EXPECT_LT(err[1], 0.2 * err[0]) << to_string(m.model);
      // Tangent at rest equals the linear-elastic tensor.
      const Mat9 D = compute_stress(m, Mat3::Identity(), kStiffness).dPdF;
      const Mat3 dP = Eigen::Map<const Mat3>(Vec9(D * Eigen::Map<const Vec9>(G.data())).data());
      EXPECT_LE((dP - linear_elastic_P(m, G)).norm(), 1e-10 * linear_elastic_P(m, G).norm());
    }
}

TEST_P(MaterialTest, ProjectionLeavesPsdTangentAlone) {
  // Small pure stretches (all principal strains > 0): every block of dP/dF is PSD, so the
  // projection must return the tangent unchanged and not raise the flag.
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(1e-3, 3e-3);
  for (const Material& m : materials())
    for (int trial = 0; trial < 5; ++trial) {
      const Mat3 Q = random_rotation(rng), R = random_rotation(rng);
      const Mat3 F = Q * R * Vec3(1 + u(rng), 1 + u(rng), 1 + u(rng)).asDiagonal() * R.transpose();
      const StressResult raw = compute_stress(m, F, kForce | kStiffness);
      const StressResult proj = compute_stress(m, F, kAll);
      EXPECT_GE(Eigen::SelfAdjointEigenSolver<Mat9>(raw.dPdF).eigenvalues().minCoeff(),
                -1e-12 * raw.dPdF.norm());
      EXPECT_LE((raw.dPdF - proj.dPdF).norm(), 1e-12 * raw.dPdF.norm());
      EXPECT_FALSE(proj.clamped);
    }
}

// ---- element level -----------------------------------------------------------------------

TEST_P(MaterialTest, ElementForceAndStiffnessMatchFiniteDifferences) {
  std::mt19937 rng(6);
  std::normal_distribution<double> n(0.0, 1.0);
  for (const Material& m : materials())
    for (const Mat3& F : test_gradients(7)) {
      const auto X = rest_tet(rng);
      const TetRest rest = compute_tet_rest(X[0], X[1], X[2], X[3]);
      const Vec12 x = deform(X, F, Vec3(n(rng), n(rng), n(rng)));
      const ElementResult r = compute_element(m, rest, x, kEnergy | kForce | kStiffness);
      const double h = 1e-6 * 0.1 * F.norm();
      Vec12 f_fd;
      Mat12 K_fd;
      for (int i = 0; i < 12; ++i) {
        Vec12 xp = x, xm = x;
        xp(i) += h;
        xm(i) -= h;
        const ElementResult rp = compute_element(m, rest, xp, kEnergy | kForce);
        const ElementResult rm = compute_element(m, rest, xm, kEnergy | kForce);
        f_fd(i) = -(rp.energy - rm.energy) / (2 * h);
        K_fd.col(i) = -(rp.force - rm.force) / (2 * h);
      }
      const double fscale = (m.mu() + m.lambda()) * rest.volume / 0.1;
      EXPECT_LE((r.force - f_fd).norm(), 1e-6 * r.force.norm() + 1e-7 * fscale)
          << to_string(m.model) << " " << describe(F);
      EXPECT_LE((r.stiffness - K_fd).norm(), 1e-6 * r.stiffness.norm())
          << to_string(m.model) << " " << describe(F);
    }
}

TEST_P(MaterialTest, ProjectedStiffnessIsSymmetricPsd) {
  std::mt19937 rng(8);
  bool any_clamped = false;
  for (const Material& m : materials())
    for (const Mat3& F : test_gradients(9)) {
      const auto X = rest_tet(rng);
      const TetRest rest = compute_tet_rest(X[0], X[1], X[2], X[3]);
      const ElementResult r = compute_element(m, rest, deform(X, F, Vec3::Zero()), kAll);
      const double norm = r.stiffness.norm();
      EXPECT_LE((r.stiffness - r.stiffness.transpose()).norm(), 1e-12 * norm);
      EXPECT_GE(min_eigenvalue(r.stiffness), -1e-9 * norm) << to_string(m.model) << " " << describe(F);
      any_clamped = any_clamped || r.projected;
    }
  // The set includes strong compression, so every model must have needed the projection.
  EXPECT_TRUE(any_clamped);
}

TEST_P(MaterialTest, RigidMotionInvariance) {
  std::mt19937 rng(10);
  std::normal_distribution<double> n(0.0, 1.0);
  for (const Material& m : materials()) {
    const auto X = rest_tet(rng);
    const TetRest rest = compute_tet_rest(X[0], X[1], X[2], X[3]);
    const double fscale = m.mu() * rest.volume / 0.1;
    // Rest and rigidly moved rest: no energy, no force.
    for (int trial = 0; trial < 5; ++trial) {
      const Mat3 R = trial == 0 ? Mat3::Identity() : random_rotation(rng);
      const Vec3 t = trial == 0 ? Vec3::Zero() : Vec3(n(rng), n(rng), n(rng));
      const ElementResult r = compute_element(m, rest, deform(X, R, t), kEnergy | kForce);
      EXPECT_LE(r.force.norm(), 1e-10 * fscale) << to_string(m.model);
      EXPECT_LE(std::abs(r.energy), 1e-12 * m.mu() * rest.volume) << to_string(m.model);
    }
    // Deformed, then moved rigidly: energy invariant, forces rotate along.
    for (const Mat3& F : test_gradients(11)) {
      const Vec12 x = deform(X, F, Vec3::Zero());
      const Mat3 R = random_rotation(rng);
      const Vec3 t(n(rng), n(rng), n(rng));
      Vec12 y;
      for (int k = 0; k < 4; ++k) y.segment<3>(3 * k) = R * x.segment<3>(3 * k) + t;
      const ElementResult a = compute_element(m, rest, x, kEnergy | kForce);
      const ElementResult b = compute_element(m, rest, y, kEnergy | kForce);
      EXPECT_NEAR(a.energy, b.energy, 1e-10 * (std::abs(a.energy) + fscale * 0.1)) << describe(F);
      for (int k = 0; k < 4; ++k)
        EXPECT_LE((R * a.force.segment<3>(3 * k) - b.force.segment<3>(3 * k)).norm(),
                  1e-9 * (a.force.norm() + fscale));
    }
  }
}

TEST_P(MaterialTest, ElementForcesHaveNoNetForceOrTorque) {
  std::mt19937 rng(12);
  std::normal_distribution<double> n(0.0, 1.0);
  for (const Material& m : materials())
    for (const Mat3& F : test_gradients(13)) {
      const auto X = rest_tet(rng);
      const TetRest rest = compute_tet_rest(X[0], X[1], X[2], X[3]);
      Vec12 x = deform(X, F, Vec3(n(rng), n(rng), n(rng)));
      const ElementResult r = compute_element(m, rest, x, kForce);
      Vec3 net = Vec3::Zero(), torque = Vec3::Zero();
      double scale = 0.0;
      for (int k = 0; k < 4; ++k) {
        net += r.force.segment<3>(3 * k);
        torque += x.segment<3>(3 * k).cross(r.force.segment<3>(3 * k));
        scale += r.force.segment<3>(3 * k).norm() * (1.0 + x.segment<3>(3 * k).norm());
      }
      EXPECT_LE(net.norm(), 1e-12 * scale) << describe(F);
      EXPECT_LE(torque.norm(), 1e-12 * scale) << describe(F);
    }
}

TEST_P(MaterialTest, PatchTestOnBoxMesh) {
  const TetMesh mesh = make_box_tet_mesh(Vec3(1, 0.5, 0.5), 3, 2, 2);
  const int nx = 3, ny = 2, nz = 2;
  const double cell = 0.25;
  std::mt19937 rng(14);
  std::uniform_real_distribution<double> u(-0.15, 0.15);
  // Boundary faces (appear in one tet only), oriented outward, for the expected traction loads.
  std::map<std::array<int, 3>, std::pair<int, std::array<int, 4>>> faces;
  for (int e = 0; e < mesh.tet_count(); ++e) {
    const auto& t = mesh.tets[e];
    for (int o = 0; o < 4; ++o) {
      std::array<int, 3> f;
      for (int q = 0, w = 0; q < 4; ++q)
        if (q != o) f[w++] = t[q];
      std::array<int, 3> key = f;
      std::sort(key.begin(), key.end());
      auto it = faces.find(key);
      if (it == faces.end())
        faces[key] = {1, {f[0], f[1], f[2], t[o]}};
      else
        it->second.first++;
    }
  }
  for (const Material& m : materials())
    for (int trial = 0; trial < 3; ++trial) {
      // Affine map with all stretches in (≈0.7, 1.3): no StVK extension, det > 0.
      Mat3 A = trial == 0 ? Mat3::Identity() : random_rotation(rng);
      Mat3 G;
      for (int i = 0; i < 9; ++i) G(i) = u(rng);
      A = A * (Mat3::Identity() + G);
      const Vec3 b(0.3, -0.2, 0.1);
      const Mat3 P_exact = closed_form(m, A).P;
      Mat3X force = Mat3X::Zero(3, mesh.vertex_count());
      const auto& X = mesh.rest_positions;
      for (const auto& t : mesh.tets) {
        const TetRest rest = compute_tet_rest(X.col(t[0]), X.col(t[1]), X.col(t[2]), X.col(t[3]));
        Vec12 x;
        for (int k = 0; k < 4; ++k) x.segment<3>(3 * k) = A * X.col(t[k]) + b;
        const Mat3 Fe = compute_deformation_gradient(rest, x);
        EXPECT_LE((compute_stress(m, Fe, kForce).P - P_exact).norm(), 1e-10 * P_exact.norm());
        const ElementResult r = compute_element(m, rest, x, kForce);
        for (int k = 0; k < 4; ++k) force.col(t[k]) += r.force.segment<3>(3 * k);
      }
      // Constant stress: f_v = −P ∮ φ_v n dA, i.e. −P Σ (area/3) n over the boundary faces at v,
      // and exactly zero at interior vertices.
      Mat3X expected = Mat3X::Zero(3, mesh.vertex_count());
      for (const auto& [key, val] : faces) {
        if (val.first != 1) continue;
        const auto& q = val.second;
        Vec3 an = 0.5 * (X.col(q[1]) - X.col(q[0])).cross(X.col(q[2]) - X.col(q[0]));
        if (an.dot(X.col(q[3]) - X.col(q[0])) > 0) an = -an;  // point away from the tet
        for (int k = 0; k < 3; ++k) expected.col(q[k]) -= P_exact * an / 3.0;
      }
      const double tol = 1e-10 * P_exact.norm() * cell * cell;
      int interior = 0;
      for (int i = 0; i <= nx; ++i)
        for (int j = 0; j <= ny; ++j)
          for (int k = 0; k <= nz; ++k) {
            const int v = (i * (ny + 1) + j) * (nz + 1) + k;
            const bool inside = i > 0 && i < nx && j > 0 && j < ny && k > 0 && k < nz;
            if (inside) {
              ++interior;
              EXPECT_LE(force.col(v).norm(), tol) << "interior vertex " << v;
              EXPECT_EQ(expected.col(v).norm(), 0.0);
            }
            EXPECT_LE((force.col(v) - expected.col(v)).norm(), tol) << "vertex " << v;
          }
      EXPECT_EQ(interior, 2);
      EXPECT_LE(force.rowwise().sum().norm(), tol);
    }
}

TEST_P(MaterialTest, InvertedElementRecovers) {
  std::mt19937 rng(15);
  for (const Material& m : materials())
    for (double s3 : {-0.3, -0.8, 0.0}) {
      const auto X = rest_tet(rng);
      const TetRest rest = compute_tet_rest(X[0], X[1], X[2], X[3]);
      Vec12 x = deform(X, Vec3(1.0, 1.0, s3).asDiagonal(), Vec3::Zero());
      // The force must raise the signed smallest singular value (un-invert). Note it need not
      // raise the volume at once: with large lambda the in-plane stretches first expand too.
      auto smallest_sigma = [&](const Vec12& y) {
        return detail::signed_svd(compute_deformation_gradient(rest, y)).sigma(2);
      };
      const ElementResult r0 = compute_element(m, rest, x, kEnergy | kForce);
      const double hs = 1e-7 * 0.1 / r0.force.norm();
      EXPECT_GT(smallest_sigma(x + hs * r0.force) - smallest_sigma(x - hs * r0.force), 0.0)
          << to_string(m.model) << " s3=" << s3;
      const double step0 = 1e-4 * 0.1 / r0.force.norm();
      EXPECT_LT(compute_element(m, rest, x + step0 * r0.force, kEnergy).energy, r0.energy);
      // Descend along the force (backtracking) until the element has positive volume again.
      auto vol = [&](const Vec12& y) {
        return signed_tet_volume(y.segment<3>(0), y.segment<3>(3), y.segment<3>(6), y.segment<3>(9));
      };
      double step = 0.01 * 0.1 / r0.force.norm();
      int it = 0;
      for (; it < 200 && vol(x) <= 0.1 * rest.volume; ++it) {
        const ElementResult r = compute_element(m, rest, x, kEnergy | kForce);
        Vec12 y = x + step * r.force;
        while (compute_element(m, rest, y, kEnergy).energy >= r.energy && step > 1e-20) {
          step *= 0.5;
          y = x + step * r.force;
        }
        x = y;
        step *= 2.0;
      }
      EXPECT_GT(vol(x), 0.1 * rest.volume) << to_string(m.model) << " s3=" << s3 << " after " << it;
    }
}

INSTANTIATE_TEST_SUITE_P(AllModels, MaterialTest,
                         ::testing::Values(MaterialModel::StVK, MaterialModel::Corotational,
                                           MaterialModel::NeoHookean),
                         [](const auto& info) { return std::string(to_string(info.param)); });

// ---- model-specific and engine checks ----------------------------------------------------

TEST(TetKernel, RestDataAndDeformationGradient) {
  std::mt19937 rng(16);
  std::normal_distribution<double> n(0.0, 1.0);
  const auto X = rest_tet(rng);
  const TetRest rest = compute_tet_rest(X[0], X[1], X[2], X[3]);
  EXPECT_NEAR(rest.volume, signed_tet_volume(X[0], X[1], X[2], X[3]), 1e-15);
  EXPECT_GT(rest.volume, 0.0);
  Vec12 x;
  for (int i = 0; i < 12; ++i) x(i) = n(rng);
  const Mat3 F = compute_deformation_gradient(rest, x);
  EXPECT_LE((deformation_gradient_jacobian(rest) * x - Eigen::Map<const Vec9>(F.data())).norm(), 1e-12 * F.norm());
  // An affine map is reproduced exactly.
  Mat3 A;
  for (int i = 0; i < 9; ++i) A(i) = n(rng);
  EXPECT_LE((compute_deformation_gradient(rest, deform(X, A, Vec3(1, 2, 3))) - A).norm(), 1e-12 * A.norm());
}

TEST(Isotropic, SignedSvdPutsReflectionInSmallestValue) {
  std::mt19937 rng(17);
  for (const Vec3& s : sigma_cases()) {
    const Mat3 F = from_sigma(s, rng);
    const auto svd = detail::signed_svd(F);
    EXPECT_NEAR(svd.U.determinant(), 1.0, 1e-12);
    EXPECT_NEAR(svd.V.determinant(), 1.0, 1e-12);
    EXPECT_LE((svd.U * svd.sigma.asDiagonal() * svd.V.transpose() - F).norm(), 1e-12 * F.norm());
    EXPECT_EQ(svd.sigma(2) < 0, F.determinant() < 0);
    EXPECT_GE(svd.sigma(0), svd.sigma(1));
    EXPECT_GE(svd.sigma(1), std::abs(svd.sigma(2)));
  }
}

// The engine's generic quotient fallbacks must agree with the analytic quotients (here SNH's,
// which is smooth under pair sign flips as the fallback assumes), also at equal σ.
struct SnhWithoutQuotients {
  detail::StableNeoHookeanModel inner;
  detail::SigmaEnergy evaluate(const Vec3& s, unsigned flags) const {
    detail::SigmaEnergy e = inner.evaluate(s, flags);
    e.has_quotients = false;
    e.q_minus.setConstant(1e30);  // must be ignored
    e.q_plus.setConstant(1e30);
    return e;
  }
};

TEST(Isotropic, GenericQuotientFallbackMatchesAnalytic) {
  const Material m = make_material(MaterialModel::NeoHookean);
  const auto snh = detail::StableNeoHookeanModel::from_lame(m.mu(), m.lambda());
  std::vector<Mat3> Fs = test_gradients(18);
  std::mt19937 rng(19);
  Fs.push_back(from_sigma(Vec3(0.7, 0.7, -0.7 + 1e-9), rng));  // σ2 + σ3 ≈ 0: the sum limit
  for (const Mat3& F : Fs)
    for (unsigned flags : {unsigned(kForce | kStiffness), unsigned(kAll)}) {
      const StressResult a = detail::isotropic_stress(snh, F, flags);
      const StressResult b = detail::isotropic_stress(SnhWithoutQuotients{snh}, F, flags);
      EXPECT_LE((a.dPdF - b.dPdF).norm(), 1e-8 * a.dPdF.norm()) << describe(F);
    }
}

TEST(Stvk, ExtensionIsC2AndMonotone) {
  for (double s0 : {detail::kStvkExtensionStart, detail::kStvkExtensionStart - detail::kStvkExtensionWidth}) {
    const double h = 1e-10;
    const auto lo = detail::stvk_extended_square(s0 - h), hi = detail::stvk_extended_square(s0 + h);
    EXPECT_NEAR(lo.u, hi.u, 1e-8);
    EXPECT_NEAR(lo.du, hi.du, 1e-8);
    EXPECT_NEAR(lo.ddu, hi.ddu, 1e-7);
  }
  for (double s = -2.005; s < 2.0; s += 0.01) {  // offset: FD steps never straddle a breakpoint
    const auto e = detail::stvk_extended_square(s);
    EXPECT_GT(e.du, 0.0);
    const double h = 1e-6;
    EXPECT_NEAR((detail::stvk_extended_square(s + h).u - detail::stvk_extended_square(s - h).u) / (2 * h), e.du, 1e-7);
    EXPECT_NEAR((detail::stvk_extended_square(s + h).du - detail::stvk_extended_square(s - h).du) / (2 * h), e.ddu, 1e-6);
    EXPECT_EQ(e.extended, s < detail::kStvkExtensionStart);
  }
}

TEST(Stvk, ExtensionFlagsAndKeepsResisting) {
  const Material m = make_material(MaterialModel::StVK);
  EXPECT_FALSE(compute_stress(m, Vec3(1.1, 0.9, 0.7).asDiagonal(), kForce).clamped);
  EXPECT_TRUE(compute_stress(m, Vec3(1.0, 1.0, 0.5).asDiagonal(), kForce).clamped);
  // Uniaxial compression: the restoring stress must keep growing as the stretch goes to zero
  // and beyond (plain StVK would fall back to zero at 0).
  double previous = 0.0;
  for (double s = 0.95; s > -1.0; s -= 0.05) {
    const double p = -compute_stress(m, Vec3(1.0, 1.0, s).asDiagonal(), kForce).P(2, 2);
    EXPECT_GT(p, previous) << "stretch " << s;
    previous = p;
  }
}

TEST(StableNeoHookean, ReparametrisationMatchesPaper) {
  const Material m = make_material(MaterialModel::NeoHookean, 0.4);
  const auto snh = detail::StableNeoHookeanModel::from_lame(m.mu(), m.lambda());
  EXPECT_NEAR(snh.mu, 4.0 / 3.0 * m.mu(), 1e-9);
  EXPECT_NEAR(snh.lambda, m.lambda() + 5.0 / 6.0 * m.mu(), 1e-9);
  // Smith et al. 2018 write alpha = 1 + mu'/lambda' − mu'/(4 lambda') in the energy's own
  // parameters.
  EXPECT_NEAR(snh.alpha, 1.0 + snh.mu / snh.lambda - snh.mu / (4.0 * snh.lambda), 1e-14);
}

}  // namespace
}  // namespace quilt
