// Accuracy of the subspace methods against full-space backward Euler on the paper's beam
// (1 × 0.1 × 0.1 m, 20 × 4 × 4 cells = 1920 tets, E = 1e7 Pa, ν = 0.35, ρ = 1000, clamped at
// x = 0, released under gravity, h = 1/90 s, 2 s), the two-step and spring baselines, energy
// behaviour, the exact inertia, and instability detection.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

using test::BeamSpec;

struct SimRun {
  std::vector<Vec3> tip;  // tip position per step, rest first
  bool ok = true;
  std::string failure;
  double max_gap = 0.0;   // springs: largest distance between two copies of a vertex, m
};

// World position of a vertex copy (runtime id) of a body in domains.
Vec3 runtime_position(World& w, int v) {
  auto& reg = w.registry();
  const SubspaceModel& m = reg.get<SubspaceModel>(w.entity(0));
  const auto domains = gather_domains(reg, m, *m.partition);
  const DomainRef& d = domains[m.partition->domain_of_vertex[v]];
  const int k = m.partition->local_index[v];
  const Vec3 xl = rest_local(m.assembly->rest_x, *d.info, v) + d.basis->U.middleRows<3>(3 * k) * d.reduced->q;
  return d.frame->c + d.frame->R * xl;
}

double spring_gap(World& w) {
  const SubspaceModel& m = w.registry().get<SubspaceModel>(w.entity(0));
  double gap = 0.0;
  for (const CouplingGroup& g : m.groups)
    for (const auto& s : g.springs) {
      const int a = m.partition->domains[g.owners[s[0]]].vertices[s[1]];
      const int b = m.partition->domains[g.owners[s[2]]].vertices[s[3]];
      gap = std::max(gap, (runtime_position(w, a) - runtime_position(w, b)).norm());
    }
  return gap;
}

SimRun simulate(const BeamSpec& spec, double T = 2.0) {
  SimRun run;
  std::string err;
  auto w = test::make_world(test::make_beam_scene(spec), &err);
  if (!w) {
    run.ok = false;
    run.failure = err;
    return run;
  }
  run.tip.push_back(w->probe_samples()[0].position);
  const int steps = static_cast<int>(std::lround(T / spec.dt));
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = w->step();
    if (!st.ok()) {
      run.ok = false;
      run.failure = st.message;
      break;
    }
    run.tip.push_back(w->probe_samples()[0].position);
    if (spec.method == BodyMethod::Springs && s % 10 == 9) run.max_gap = std::max(run.max_gap, spring_gap(*w));
  }
  return run;
}

// Full-space reference, once per Young's modulus.
const SimRun& reference(double E) {
  static std::map<double, SimRun> cache;
  auto it = cache.find(E);
  if (it != cache.end()) return it->second;
  BeamSpec spec = test::default_beam();
  spec.material.youngs_modulus = E;
  spec.method = BodyMethod::Full;
  spec.settings.newton_tolerance = 1e-9;
  return cache.emplace(E, simulate(spec)).first->second;
}

// Max over time of the tip error, divided by the reference tip's peak displacement.
double tip_error(const SimRun& run, const SimRun& ref) {
  double peak = 0.0, err = 0.0;
  for (const Vec3& p : ref.tip) peak = std::max(peak, (p - ref.tip.front()).norm());
  if (run.tip.size() < ref.tip.size()) return INFINITY;
  for (std::size_t i = 0; i < ref.tip.size(); ++i) err = std::max(err, (run.tip[i] - ref.tip[i]).norm());
  return err / peak;
}

BeamSpec beam(int modes, BasisMethod basis = BasisMethod::InterfaceAware, double E = 1e7) {
  BeamSpec b = test::default_beam();
  b.modes = modes;
  b.basis = basis;
  b.material.youngs_modulus = E;
  return b;
}

TEST(MultidomainAccuracy, InterfaceAwareBasisTracksFullSpace) {
  const SimRun& ref = reference(1e7);
  ASSERT_TRUE(ref.ok) << ref.failure;
  double peak = 0.0;
  for (const Vec3& p : ref.tip) peak = std::max(peak, (p - ref.tip.front()).norm());
  std::printf("full space: peak tip displacement %.4f m over 2 s\n", peak);
  std::map<int, double> err;
  for (int r : {10, 20, 40}) {
    const SimRun run = simulate(beam(r));
    ASSERT_TRUE(run.ok) << run.failure;
    err[r] = tip_error(run, ref);
    std::printf("interface_aware, 2 domains × %d modes: max tip error %.3f%% of the peak\n", r, 100 * err[r]);
  }
  EXPECT_LT(err[20], 0.02);
  const SimRun free_if = simulate(beam(20, BasisMethod::FreeInterface));
  ASSERT_TRUE(free_if.ok) << free_if.failure;
  const double e_free = tip_error(free_if, ref);
  std::printf("free_interface, 2 domains × 20 modes: max tip error %.3f%% of the peak\n", 100 * e_free);
  EXPECT_GT(e_free, err[20]);  // the joined free-interface bases are too stiff at the cut
  BeamSpec one = beam(20);
  one.method = BodyMethod::Subspace;
  one.cuts.clear();
  const SimRun single = simulate(one);
  ASSERT_TRUE(single.ok) << single.failure;
  std::printf("subspace (one domain) × 20 modes: max tip error %.3f%% of the peak\n", 100 * tip_error(single, ref));
}

TEST(MultidomainAccuracy, SoftBeamLargeRotationWithOneAndThreeNewtonSteps) {
  const SimRun& ref = reference(1e6);
  ASSERT_TRUE(ref.ok) << ref.failure;
  double peak = 0.0;
  for (const Vec3& p : ref.tip) peak = std::max(peak, (p - ref.tip.front()).norm());
  struct Case {
    int modes, newton;
    TangentModel tangent = TangentModel::Auto;  // the clamped beam: the paper's symmetric matrix
  };
  for (const Case c : {Case{20, 1}, Case{20, 3}, Case{40, 3}, Case{20, 3, TangentModel::Full}}) {
    BeamSpec b = beam(c.modes, BasisMethod::InterfaceAware, 1e6);
    b.settings.newton_iterations = c.newton;
    b.settings.tangent = c.tangent;
    const SimRun run = simulate(b);
    ASSERT_TRUE(run.ok) << run.failure;
    const double e = tip_error(run, ref);
    std::printf("E = 1e6 (peak tip displacement %.3f m), %d modes, %d Newton iteration(s)%s: max tip error %.2f%% of the peak\n",
                peak, c.modes, c.newton, c.tangent == TangentModel::Full ? ", full tangent" : "", 100 * e);
    EXPECT_LT(e, 0.25);  // bounded; the issue asks for the numbers, reported above
  }
}

TEST(MultidomainAccuracy, SpringCouplingSweep) {
  const SimRun& ref = reference(1e7);
  ASSERT_TRUE(ref.ok) << ref.failure;
  const SimRun md = simulate(beam(20));
  const double e_md = tip_error(md, ref);
  int completed = 0;
  for (double k : {1e2, 1e4, 1e6, 1e8, 1e10}) {
    BeamSpec b = beam(20);
    b.method = BodyMethod::Springs;
    b.spring_stiffness = k;
    const SimRun run = simulate(b);
    if (run.ok) ++completed;
    std::printf("springs κ = %.0e N/m: %s, max tip error %.2f%% of the peak, largest interface gap %.3e m (multidomain: %.2f%%)\n",
                k, run.ok ? "completed" : ("failed: " + run.failure).c_str(), 100 * tip_error(run, ref), run.max_gap,
                100 * e_md);
    if (k == 1e2 && run.ok) { EXPECT_GT(run.max_gap, 1e-3); }  // soft springs open the cut
  }
  EXPECT_GE(completed, 1);
}

// Free two-domain beam (E = 1e5) released from a bent shape, no gravity, no damping: total energy
// (kinetic + elastic of the reconstructed full-space state) after 2 s over the initial one.
double energy_kept(BodyMethod method, double dt) {
  BeamSpec b = test::default_beam();
  b.material.youngs_modulus = 1e5;  // first bending mode ≈ 1 Hz, as slow as the paper's beams
  b.cells = {10, 2, 2};
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.method = method;
  b.dt = dt;
  b.modes = 12;
  std::string err;
  auto w = test::make_world(test::make_beam_scene(b), &err);
  EXPECT_TRUE(w) << err;
  if (!w) return NAN;
  const int n = w->vertex_count(0);
  const Mat3X X0 = w->positions(0);
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n);
  // Pure bending w(x) = a (x − ½)²: sections rotate with the slope (u = −(z − z̄) w').
  for (int k = 0; k < n; ++k) {
    const double s = X0(0, k) - 0.5, a = 0.1;
    x[3 * k + 0] -= (X0(2, k) - 0.05) * 2 * a * s;
    x[3 * k + 2] += a * s * s;
  }
  EXPECT_TRUE(w->set_state(0, x, VecX::Zero(3 * n)));
  const FemAssembly& fem = *w->registry().get<FemModel>(w->entity(0)).assembly;
  auto energy = [&] {
    const Mat3X xx = w->positions(0);
    return test::kinetic_energy(*w) + compute_elastic_energy(fem, Eigen::Map<const VecX>(xx.data(), 3 * n));
  };
  const double e0 = energy();
  const int steps = static_cast<int>(std::lround(2.0 / dt));
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = w->step();
    EXPECT_TRUE(st.ok()) << st.message;
    if (!st.ok()) return NAN;
  }
  return energy() / e0;
}

// The two-step scheme drops only h² K_rq (q̇' − q̇) from the one-step system, so as h shrinks
// its energy history must approach the one-step one: a consistency check of the baseline
// (holding q̇' = 0 in its rigid solve instead lost more energy at smaller h, never converging).
TEST(MultidomainAccuracy, TwoStepConvergesToOneStepAsTheStepShrinks) {
  std::vector<double> gap;
  for (double dt : {1.0 / 30, 1.0 / 300, 1.0 / 3000}) {
    const double one = energy_kept(BodyMethod::Multidomain, dt);
    const double two = energy_kept(BodyMethod::TwoStep, dt);
    std::printf("free bent beam, 2 s at h = 1/%.0f: energy kept one-step %.4f, two-step %.4f\n", 1 / dt, one, two);
    gap.push_back(std::abs(one - two));
  }
  EXPECT_LT(gap[2], gap[1]);
  EXPECT_LT(gap[1], gap[0]);
  EXPECT_LT(gap[2], 0.02);
}

// |L(1 s)| / |L(0)| of a free, spinning, deforming bar (E = 1e5, ω = (0, 1.5, 5) rad/s), in
// the paper's scheme (symmetric matrix, no momentum correction: the default keeps |L| to
// round-off, rotation_test.cpp), where it measures the inertia model.
double spin_momentum_ratio(InertiaModel inertia, double dt) {
  BeamSpec b = test::default_beam();
  b.cells = {8, 2, 2};
  b.material.youngs_modulus = 1e5;
  b.material.poisson_ratio = 0.3;
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.dt = dt;
  b.modes = 20;
  b.settings.inertia = inertia;
  b.settings.tangent = TangentModel::Symmetric;
  b.settings.angular_momentum = AngularMomentum::Solver;
  std::string err;
  auto w = test::make_world(test::make_beam_scene(b), &err);
  EXPECT_TRUE(w) << err;
  if (!w) return NAN;
  const int n = w->vertex_count(0);
  const Mat3X X0 = w->positions(0);
  const VecX& m = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
  const Vec3 com = X0 * m / m.sum(), omega(0.0, 1.5, 5.0);
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) v.segment<3>(3 * k) = omega.cross(X0.col(k) - com);
  EXPECT_TRUE(w->set_state(0, x, v));
  const double L0 = test::angular_momentum(*w).norm();
  const int steps = static_cast<int>(std::lround(1.0 / dt));
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = w->step();
    EXPECT_TRUE(st.ok()) << st.message;
    if (!st.ok()) return NAN;
  }
  return test::angular_momentum(*w).norm() / L0;
}

TEST(MultidomainAccuracy, ExactInertiaAngularMomentumConvergesWithStepSize) {
  std::vector<double> exact, paper;
  for (double dt : {1.0 / 90, 1.0 / 360, 1.0 / 1440}) {
    exact.push_back(spin_momentum_ratio(InertiaModel::Exact, dt));
    paper.push_back(spin_momentum_ratio(InertiaModel::Paper, dt));
    std::printf("spinning bar, 1 s at h = 1/%.0f: |L|/|L0| exact inertia %.4f, paper inertia %.4f\n", 1 / dt,
                exact.back(), paper.back());
  }
  // Backward Euler loses momentum at O(h): with the exact mass the loss must shrink as h does.
  EXPECT_LT(std::abs(1 - exact[1]), std::abs(1 - exact[0]));
  EXPECT_LT(std::abs(1 - exact[2]), std::abs(1 - exact[1]));
  EXPECT_LT(std::abs(1 - exact[2]), 0.3 * std::abs(1 - exact[0]));
}

TEST(MultidomainAccuracy, EnergyJumpFailsTheStepAndKeepsTheLastValidState) {
  BeamSpec b = test::default_beam();
  b.cells = {8, 2, 2};
  b.modes = 12;
  std::string err;
  auto w = test::make_world(test::make_beam_scene(b), &err);
  ASSERT_TRUE(w) << err;
  for (int s = 0; s < 5; ++s) ASSERT_TRUE(w->step().ok());
  // Negative mass-proportional damping (which no scene can ask for) pumps energy in.
  w->registry().get<FemModel>(w->entity(0)).damping.alpha = -40.0;
  StepStatus failed;
  Mat3X before;
  for (int s = 0; s < 200 && failed.ok(); ++s) {
    before = w->positions(0);
    failed = w->step();
  }
  ASSERT_TRUE(failed.failed());
  EXPECT_TRUE(failed.has(StepFlag::EnergyJump) || failed.has(StepFlag::NonFiniteState) ||
              failed.has(StepFlag::FactorizationFailed));
  EXPECT_NE(failed.message.find("body 'beam'"), std::string::npos) << failed.message;
  std::printf("detected: %s\n", failed.message.c_str());
  EXPECT_EQ((w->positions(0) - before).cwiseAbs().maxCoeff(), 0.0);  // rolled back
  EXPECT_TRUE(w->positions(0).allFinite());
}

}  // namespace
}  // namespace quilt
