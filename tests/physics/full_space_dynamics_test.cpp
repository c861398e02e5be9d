// Full-space backward Euler: conservation laws, consistency with the static solve, and
// failure handling. Free bodies use a generated 0.4 × 0.1 × 0.1 m bar.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/static_solve.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

struct Bar {
  TetMesh mesh;
  FemModel fem;
  Pins pins;
  FullSpaceState state;
  FullSpaceWorkspace ws;
  VecX f_ext;
};

Bar make_bar(double E, MaterialModel model, bool clamp) {
  Bar b;
  b.mesh = make_box_tet_mesh(Vec3(0.4, 0.1, 0.1), 8, 2, 2);
  Material m;
  m.model = model;
  m.youngs_modulus = E;
  m.poisson_ratio = 0.3;
  m.density = 1000.0;
  b.fem.assembly = make_fem_assembly(b.mesh, m);
  b.fem.vertex_mass = compute_lumped_masses(b.mesh, m.density);
  b.fem.total_mass = b.fem.vertex_mass.sum();
  const int n = b.mesh.vertex_count();
  std::vector<char> clamped(n, 0);
  for (int k = 0; k < n; ++k) clamped[k] = clamp && b.mesh.rest_positions(0, k) < 1e-9;
  b.pins = make_pins(b.mesh.rest_positions, clamped);
  b.state.x = Eigen::Map<const VecX>(b.mesh.rest_positions.data(), 3 * n);
  b.state.v = VecX::Zero(3 * n);
  b.f_ext = VecX::Zero(3 * n);
  return b;
}

Vec3 linear_momentum(const Bar& b) {
  Vec3 p = Vec3::Zero();
  for (int k = 0; k < b.mesh.vertex_count(); ++k) p += b.fem.vertex_mass[k] * b.state.v.segment<3>(3 * k);
  return p;
}

Vec3 angular_momentum(const Bar& b) {
  Vec3 L = Vec3::Zero();
  for (int k = 0; k < b.mesh.vertex_count(); ++k)
    L += b.fem.vertex_mass[k] * b.state.x.segment<3>(3 * k).cross(b.state.v.segment<3>(3 * k));
  return L;
}

// Released from a bent shape with a drift velocity, no external force: Σ m v is constant.
TEST(FullSpaceDynamics, FreeBodyConservesLinearMomentum) {
  for (MaterialModel model : {MaterialModel::StVK, MaterialModel::NeoHookean}) {
    Bar b = make_bar(1e5, model, false);
    init_full_space_workspace(b.fem, b.pins, b.ws);
    for (int k = 0; k < b.mesh.vertex_count(); ++k) {
      const double s = b.mesh.rest_positions(0, k) / 0.4;
      b.state.x[3 * k + 2] += 0.08 * s * s;            // bend
      b.state.v.segment<3>(3 * k) = Vec3(0.3, -0.2, 0.1);  // drift
    }
    const Vec3 p0 = linear_momentum(b);
    WorldSettings settings;
    double worst = 0.0;
    for (int s = 0; s < 100; ++s) {
      StepStatus st = step_full_space(b.fem, b.pins, b.f_ext, settings, 0.01, b.state, b.ws);
      ASSERT_TRUE(st.ok()) << st.message;
      worst = std::max(worst, (linear_momentum(b) - p0).norm());
    }
    EXPECT_LT(worst, 1e-12 * p0.norm()) << to_string(model);
    std::printf("%s: linear momentum drift over 100 steps %.2e (|p| = %.3e kg m/s)\n",
                std::string(to_string(model)).c_str(), worst, p0.norm());
  }
}

// Backward Euler changes L by −h² Σ v' × f(x') per step, so its drift over a fixed time must
// shrink roughly in proportion to h.
TEST(FullSpaceDynamics, AngularMomentumDriftShrinksWithStepSize) {
  const double T = 0.5, omega = 6.0;
  double prev_drift = 1e300;
  for (double h : {0.02, 0.01, 0.005}) {
    Bar b = make_bar(2e5, MaterialModel::NeoHookean, false);
    init_full_space_workspace(b.fem, b.pins, b.ws);
    Vec3 com = Vec3::Zero();
    for (int k = 0; k < b.mesh.vertex_count(); ++k)
      com += b.fem.vertex_mass[k] * b.mesh.rest_positions.col(k);
    com /= b.fem.total_mass;
    for (int k = 0; k < b.mesh.vertex_count(); ++k)
      b.state.v.segment<3>(3 * k) = Vec3(0, 0, omega).cross(b.mesh.rest_positions.col(k) - com);
    const Vec3 L0 = angular_momentum(b);
    WorldSettings settings;
    settings.newton_tolerance = 1e-10;
    const int steps = static_cast<int>(std::lround(T / h));
    for (int s = 0; s < steps; ++s)
      ASSERT_TRUE(step_full_space(b.fem, b.pins, b.f_ext, settings, h, b.state, b.ws).ok());
    const double drift = (angular_momentum(b) - L0).norm() / L0.norm();
    std::printf("h = %.4f s: relative angular momentum drift over %.1f s = %.4e\n", h, T, drift);
    EXPECT_LT(drift, 0.75 * prev_drift) << "drift must shrink when h is halved";
    prev_drift = drift;
  }
}

// A clamped bar with strong mass damping settles to the static equilibrium.
TEST(FullSpaceDynamics, DampedDynamicsSettlesToStaticEquilibrium) {
  Bar b = make_bar(2e5, MaterialModel::StVK, true);
  b.fem.damping.alpha = 20.0;
  init_full_space_workspace(b.fem, b.pins, b.ws);
  for (int k = 0; k < b.mesh.vertex_count(); ++k) b.f_ext[3 * k + 2] = -9.81 * b.fem.vertex_mass[k];
  StaticSettings ss;
  auto eq = solve_static(*b.fem.assembly, b.pins, b.f_ext, ss);
  ASSERT_TRUE(eq.ok()) << eq.error().to_string();
  WorldSettings settings;
  for (int s = 0; s < 400; ++s)
    ASSERT_TRUE(step_full_space(b.fem, b.pins, b.f_ext, settings, 0.01, b.state, b.ws).ok());
  const Vec3 lo = b.mesh.rest_positions.rowwise().minCoeff();
  const double sag = (eq->x - b.fem.assembly->rest_x).cwiseAbs().maxCoeff();
  EXPECT_GT(sag, 0.005);  // the load is not trivial
  EXPECT_LT((b.state.x - eq->x).cwiseAbs().maxCoeff(), 1e-3 * sag);
  (void)lo;
}

// An absurd force drives the state non-finite: the step fails, names the system, and the state
// stays where it was.
TEST(FullSpaceDynamics, NonFiniteStepIsReportedAndRolledBack) {
  Bar b = make_bar(1e5, MaterialModel::StVK, true);
  init_full_space_workspace(b.fem, b.pins, b.ws);
  b.f_ext[3 * (b.mesh.vertex_count() - 1)] = 1e306;
  const FullSpaceState before = b.state;
  WorldSettings settings;
  StepStatus st = step_full_space(b.fem, b.pins, b.f_ext, settings, 0.01, b.state, b.ws);
  EXPECT_TRUE(st.failed());
  EXPECT_TRUE(st.has(StepFlag::NonFiniteState) || st.has(StepFlag::FactorizationFailed));
  EXPECT_NE(st.message.find("full_space_implicit"), std::string::npos) << st.message;
  EXPECT_EQ(b.state.x, before.x);
  EXPECT_EQ(b.state.v, before.v);
}

}  // namespace
}  // namespace quilt
