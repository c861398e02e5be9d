// Full-space FEM against beam theory: static tip deflection (Euler–Bernoulli) and the first
// clamped bending frequency, on generated cantilevers 1 × 0.1 × 0.1 m (E = 1e6 Pa, ν = 0.3,
// ρ = 1000 kg/m³, clamped at x = 0, gravity −z).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>

#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/modal_analysis.hpp"
#include "quilt/engine/fem/static_solve.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

constexpr double kE = 1e6, kNu = 0.3, kRho = 1000.0, kL = 1.0, kH = 0.1;
constexpr double kArea = kH * kH, kI = kH * kH * kH * kH / 12.0;

struct Cantilever {
  TetMesh mesh;
  std::shared_ptr<const FemAssembly> fem;
  VecX mass;
  Pins pins;
};

Cantilever make(int nx, int nyz, MaterialModel model) {
  Cantilever c;
  c.mesh = test::make_cantilever(nx, nyz);
  Material m;
  m.model = model;
  m.youngs_modulus = kE;
  m.poisson_ratio = kNu;
  m.density = kRho;
  c.fem = make_fem_assembly(c.mesh, m);
  c.mass = compute_lumped_masses(c.mesh, kRho);
  const int n = c.mesh.vertex_count();
  std::vector<char> clamped(n, 0);
  for (int k = 0; k < n; ++k) clamped[k] = c.mesh.rest_positions(0, k) < 1e-9;
  c.pins = make_pins(c.mesh.rest_positions, clamped);
  return c;
}

// Mean z-displacement of the vertices on the free end face x = L.
double tip_deflection(const Cantilever& c, const VecX& x) {
  double sum = 0.0;
  int count = 0;
  for (int k = 0; k < c.mesh.vertex_count(); ++k)
    if (c.mesh.rest_positions(0, k) > kL - 1e-9) {
      sum += x[3 * k + 2] - c.mesh.rest_positions(2, k);
      ++count;
    }
  return sum / count;
}

double static_tip(int nx, int nyz, double g, MaterialModel model) {
  Cantilever c = make(nx, nyz, model);
  VecX f(3 * c.mesh.vertex_count());
  for (int k = 0; k < c.mesh.vertex_count(); ++k) f.segment<3>(3 * k) = c.mass[k] * Vec3(0, 0, -g);
  StaticSettings s;
  s.load_steps = 1;
  auto r = solve_static(*c.fem, c.pins, f, s);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? tip_deflection(c, r->x) : 0.0;
}

// Small load (g/100, so the tip moves 1.5% of L): Euler–Bernoulli δ = ρgAL⁴/(8EI).
// Linear tets lock in bending (error ∝ h^1.7 here: 20.7% at 40×4×4, 6.3% at 80×8×8), so the
// refined mesh is 100×10×10 (60K tets, ~10 s).
TEST(CantileverStatic, TipDeflectionMatchesEulerBernoulliAndConverges) {
  const double g = 0.0981;
  const double delta_eb = kRho * g * kArea * std::pow(kL, 4) / (8.0 * kE * kI);
  const int meshes[][2] = {{20, 2}, {50, 5}, {100, 10}};
  double prev_err = 1e9;
  for (const auto& m : meshes) {
    const double tip = -static_tip(m[0], m[1], g, MaterialModel::StVK);
    const double err = std::abs(tip - delta_eb) / delta_eb;
    std::printf("cantilever static %dx%dx%d: tip %.6e m, Euler-Bernoulli %.6e m, error %.2f%%\n",
                m[0], m[1], m[1], tip, delta_eb, 100 * err);
    EXPECT_LT(err, prev_err) << "error must shrink under refinement";
    prev_err = err;
  }
  EXPECT_LT(prev_err, 0.05);
}

// First clamped bending frequency f₁ = (β₁L)²/(2π) √(EI/(ρAL⁴)), β₁L = 1.8751.
TEST(CantileverModal, FirstBendingFrequencyMatchesBeamTheory) {
  const double f_beam =
      1.87510407 * 1.87510407 / (2 * std::numbers::pi) * std::sqrt(kE * kI / (kRho * kArea * std::pow(kL, 4)));
  const int meshes[][2] = {{20, 2}, {40, 4}, {80, 8}};
  double prev_err = 1e9;
  for (const auto& m : meshes) {
    Cantilever c = make(m[0], m[1], MaterialModel::StVK);
    Warnings w;
    auto r = compute_modes(*c.fem, c.mass, c.pins.is_pinned, 2, w);
    ASSERT_TRUE(r.ok()) << r.error().to_string();
    EXPECT_TRUE(w.empty());
    const double f1 = r->frequencies_hz()[0];
    const double err = std::abs(f1 - f_beam) / f_beam;
    std::printf("cantilever modal %dx%dx%d: f1 %.5f Hz, beam theory %.5f Hz, error %.2f%%\n", m[0],
                m[1], m[1], f1, f_beam, 100 * err);
    EXPECT_LT(err, prev_err);
    prev_err = err;
  }
  EXPECT_LT(prev_err, 0.05);
}

// Free–free beam: six rigid modes dropped (and near zero), first bending mode at
// f₁ = (β₁L)²/(2π) √(EI/(ρAL⁴)) with β₁L = 4.7300.
TEST(FreeBeamModal, RigidModesNearZeroAndFirstBendingFrequency) {
  const double f_beam =
      4.73004074 * 4.73004074 / (2 * std::numbers::pi) * std::sqrt(kE * kI / (kRho * kArea * std::pow(kL, 4)));
  Cantilever c = make(80, 8, MaterialModel::StVK);
  Warnings w;
  auto r = compute_modes(*c.fem, c.mass, {}, 2, w);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  EXPECT_TRUE(w.empty()) << w.front();
  ASSERT_EQ(r->rigid_eigenvalues.size(), 6);
  EXPECT_LT(r->rigid_eigenvalues.cwiseAbs().maxCoeff(), 1e-6 * r->eigenvalues[0]);
  const double f1 = r->frequencies_hz()[0];
  std::printf("free-free beam 80x8x8: f1 %.5f Hz, beam theory %.5f Hz, error %.2f%%\n", f1, f_beam,
              100 * std::abs(f1 - f_beam) / f_beam);
  EXPECT_NEAR(f1 / f_beam, 1.0, 0.05);
  // Square section: the two bending modes have the same frequency.
  EXPECT_NEAR(r->frequencies_hz()[1] / f1, 1.0, 1e-3);
}

// At small strain the three materials are the same linear elasticity.
TEST(CantileverStatic, MaterialsAgreeAtSmallStrain) {
  const double stvk = static_tip(30, 3, 0.0981, MaterialModel::StVK);
  for (MaterialModel m : {MaterialModel::Corotational, MaterialModel::NeoHookean}) {
    const double tip = static_tip(30, 3, 0.0981, m);
    EXPECT_NEAR(tip / stvk, 1.0, 0.01) << to_string(m);
  }
}

}  // namespace
}  // namespace quilt
