// A thrown body keeps spinning (issue 16): free bodies in domains keep |L| to round-off
// (MomentumCorrection), their energy stays within 1% of its start, their spin rate is what the
// continuum predicts (the drop is the centrifugal stretch raising the inertia) and their stretch
// matches the spinning rod's steady state; a tumbling body follows Euler's equations. Checked
// on an unstructured TetGen bar and on a shared armadillo mesh, never on a box grid.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <memory>

#include <Eigen/Eigenvalues>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/boundary_faces.hpp"
#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/static_solve.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/engine/io/tetrahedralize.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

// An unstructured 1 × 0.1 × 0.1 m bar along x (TetGen on the box's surface), ~3.5K tets.
std::shared_ptr<const TetMesh> unstructured_bar() {
  static std::shared_ptr<const TetMesh> mesh = test::unstructured_bar(7e-6, "rotation_mesh");
  return mesh;
}

struct SpinSpec {
  double omega = 10.0;  ///< rad/s about z
  bool start_stretched = false;  ///< start at the full mesh's steady stretch instead of at rest length
  BodyMethod method = BodyMethod::Multidomain;
  int domains = 3;      ///< plane cuts along x
  double h = 1.0 / 60.0;
  AngularMomentum momentum = AngularMomentum::Conserve;
  InterfaceCubature interface = InterfaceCubature::Exact;
  bool spin_modes = true;
  double max_turn = 0.2;
};

struct SpinResult {
  bool ok = false;
  int tets = 0;
  double rate_ratio = 0;     ///< spin rate of the tip-to-root line over the last 0.1 s / ω₀
  double L_drift = 0;        ///< max ||L(t)| − |L(0)|| / |L(0)| about the centre of mass
  double L_turn = 0;         ///< max angle between L(t) and L(0), rad
  double p_drift = 0;        ///< max |p(t) − p(0)|, kg m/s
  double energy_change = 0;  ///< max |E(t) − E(0)| / E(0), kinetic + elastic
  double mean_stretch = 0;   ///< (tip-to-root length − rest) averaged over the last 0.5 s, m
  double static_stretch = 0; ///< the same at full-space equilibrium in the frame spinning at ω₀, m
  std::int64_t substeps = 0; ///< extra substeps the world took for the spin (WorldStats)
  double energy_rise = 0;    ///< max (E(t) − E(0)) / E(0): how far the energy ever rose
  double energy_end = 0;     ///< (E(1 s) − E(0)) / E(0)
  double energy_after_transient = 0;  ///< max |E(t) − E(2h)| / E(0) over the steps after the second
  double elastic_end = 0;    ///< elastic energy at 1 s / E(0)
  std::string message;
};

SceneDesc spin_scene(const SpinSpec& spec, const std::shared_ptr<const TetMesh>& mesh) {
  SceneDesc scene;
  scene.path = "spinning_bar.toml";
  scene.settings.dt = spec.h;
  scene.settings.gravity = Vec3::Zero();
  scene.settings.angular_momentum = spec.momentum;
  BodyDesc b;
  b.name = "bar";
  b.mesh.tets = mesh;
  b.method = spec.method;
  b.material = test::default_beam().material;  // StVK, E = 1e7, ν = 0.35, ρ = 1000
  if (spec.method != BodyMethod::Subspace) {
    b.has_domains = true;
    b.partition.method = PartitionMethod::Planes;
    for (int k = 1; k < spec.domains; ++k) b.partition.planes.push_back(Eigen::Vector4d(1, 0, 0, double(k) / spec.domains));
  }
  b.basis.modes = 20;
  b.basis.spin_modes = spec.spin_modes;
  scene.settings.max_turn = spec.max_turn;
  if (spec.method == BodyMethod::Springs) b.spring_stiffness = 1e6;
  if (spec.interface != InterfaceCubature::Exact) {
    b.cubature.domain = DomainCubature::Optimized;
    b.cubature.interface = spec.interface;
  }
  b.initial.angular_velocity = Vec3(0, 0, spec.omega);
  scene.bodies.push_back(b);
  return scene;
}

SpinResult spin(const SpinSpec& spec) {
  SpinResult out;
  auto mesh = unstructured_bar();
  if (!mesh) return out;
  out.tets = static_cast<int>(mesh->tets.size());
  auto w = test::make_world(spin_scene(spec, mesh), &out.message);
  if (!w) return out;
  const BodyId id = w->body_ids().front();
  const VecX& m = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
  const auto& fem = *w->registry().get<FemModel>(w->entity(0)).assembly;
  const Mat3X X0 = w->positions(id);
  std::vector<int> root, tip;
  for (int k = 0; k < X0.cols(); ++k) {
    if (X0(0, k) < 1e-9) root.push_back(k);
    if (X0(0, k) > 1.0 - 1e-9) tip.push_back(k);
  }
  auto axis = [&](const Mat3X& x) {
    Vec3 a = Vec3::Zero(), c = Vec3::Zero();
    for (int k : root) a += x.col(k);
    for (int k : tip) c += x.col(k);
    return Vec3(c / static_cast<double>(tip.size()) - a / static_cast<double>(root.size()));
  };
  const double rest_length = axis(X0).norm();
  {
    // The steady state the spin oscillates about: static equilibrium of the full mesh under
    // the centrifugal load m_k ω²(x_k − axis) (at the rest positions: the strain is 1e-3), with
    // the middle cross-section's surface held to remove the rigid modes.
    std::vector<char> pinned(static_cast<std::size_t>(X0.cols()), 0);
    VecX f = VecX::Zero(3 * X0.cols());
    for (int k = 0; k < X0.cols(); ++k) {
      pinned[static_cast<std::size_t>(k)] = std::abs(X0(0, k) - 0.5) < 1e-9 ? 1 : 0;
      f.segment<3>(3 * k) = m[k] * spec.omega * spec.omega * Vec3(X0(0, k) - 0.5, X0(1, k) - 0.05, 0.0);
    }
    auto st = solve_static(fem, make_pins(X0, pinned), f, StaticSettings{});
    if (!st.ok()) {
      out.message = st.error().to_string();
      return out;
    }
    const VecX& xs = st.value().x;
    out.static_stretch = axis(Eigen::Map<const Mat3X>(xs.data(), 3, X0.cols())).norm() - rest_length;
    if (spec.start_stretched) {
      // Spinning rigidly at the steady stretch about its own centre of mass.
      const Eigen::Map<const Mat3X> xm(xs.data(), 3, X0.cols());
      const Vec3 c = xm * m / m.sum();
      VecX v(xs.size());
      for (int k = 0; k < X0.cols(); ++k) v.segment<3>(3 * k) = Vec3(0, 0, spec.omega).cross(xm.col(k) - c);
      if (!w->set_state(id, xs, v)) {
        out.message = "set_state refused the stretched start";
        return out;
      }
    }
  }
  VecX force(3 * X0.cols());
  double elastic = 0.0, E2 = 0.0;
  auto measure = [&](Vec3& L, Vec3& p, double& E) {
    const Mat3X x = w->positions(id), v = w->velocities(id);
    const Vec3 c = x * m / m.sum();
    L.setZero();
    p = v * m;
    double kinetic = 0.0;
    for (int k = 0; k < x.cols(); ++k) {
      L += m[k] * (x.col(k) - c).cross(v.col(k));
      kinetic += 0.5 * m[k] * v.col(k).squaredNorm();
    }
    const AssemblyStats st = compute_elastic_forces(fem, Eigen::Map<const VecX>(x.data(), x.size()), force);
    E = kinetic + st.energy;
    elastic = st.energy;
  };
  Vec3 L0, p0;
  double E0;
  measure(L0, p0, E0);
  const int steps = static_cast<int>(std::lround(1.0 / spec.h));
  const int window = static_cast<int>(std::lround(0.1 / spec.h));
  const int late = steps / 2;
  double angle = 0.0, angle_mark = 0.0, stretch_sum = 0.0;
  Vec3 prev = axis(X0);
  for (int s = 1; s <= steps; ++s) {
    const StepStatus st = w->step();
    if (!st.ok()) {
      out.message = st.message;
      return out;
    }
    const Mat3X x = w->positions(id);
    const Vec3 a = axis(x);
    // The axis's rotation about z (it stays in the xy plane), unwrapped step by step.
    angle += std::atan2(prev.x() * a.y() - prev.y() * a.x(), prev.x() * a.x() + prev.y() * a.y());
    prev = a;
    if (s > late) stretch_sum += a.norm() - rest_length;
    if (s == steps - window) angle_mark = angle;
    Vec3 L, p;
    double E;
    measure(L, p, E);
    out.L_drift = std::max(out.L_drift, std::abs(L.norm() - L0.norm()) / L0.norm());
    out.L_turn = std::max(out.L_turn, std::acos(std::clamp(L.normalized().dot(L0.normalized()), -1.0, 1.0)));
    out.p_drift = std::max(out.p_drift, (p - p0).norm());
    out.energy_change = std::max(out.energy_change, std::abs(E - E0) / E0);
    out.energy_rise = std::max(out.energy_rise, (E - E0) / E0);
    if (s == 2) E2 = E;
    if (s > 2) out.energy_after_transient = std::max(out.energy_after_transient, std::abs(E - E2) / E0);
    if (s == steps) {
      out.energy_end = (E - E0) / E0;
      out.elastic_end = elastic / E0;
    }
  }
  out.rate_ratio = (angle - angle_mark) / (window * spec.h) / spec.omega;
  out.mean_stretch = stretch_sum / (steps - late);
  out.substeps = w->stats().spin_substeps;
  out.ok = true;
  return out;
}

// ΔL = ρω²L³/(12E): the steady stretch of a free rod of length L spinning about its middle.
double rod_stretch(double omega) { return 1000.0 * omega * omega / (12.0 * 1e7); }

void report(const char* what, const SpinSpec& s, const SpinResult& r) {
  std::printf("%-44s ω = %2g rad/s, h = 1/%g (%d tets): spin rate %.4f of the start, ||L|−|L0||/|L0| %.1e, "
              "L turned %.2e rad, |Δp| %.1e, |ΔE|/E %.4f, stretch %.3e m (full-space steady state %.3e m, %+.1f%%; "
              "rod formula %.3e m); %lld extra substeps\n",
              what, s.omega, 1.0 / s.h, r.tets, r.rate_ratio, r.L_drift, r.L_turn, r.p_drift, r.energy_change,
              r.mean_stretch, r.static_stretch, 100.0 * (r.mean_stretch / r.static_stretch - 1.0), rod_stretch(s.omega),
              static_cast<long long>(r.substeps));
}

void expect_kept(const SpinSpec& s, const SpinResult& r, double min_rate, double stretch_tolerance) {
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_GE(r.rate_ratio, min_rate);
  EXPECT_LE(r.rate_ratio, 1.0);  // the stretch raises the inertia: the spin can only slow
  EXPECT_LT(r.L_drift, 1e-9);
  EXPECT_LT(r.energy_change, 0.01);
  EXPECT_LT(r.p_drift, 1e-9);
  // The steady state itself is the rod's (a check of the reference, not of the method).
  EXPECT_NEAR(r.static_stretch, rod_stretch(s.omega), 0.1 * rod_stretch(s.omega));
  EXPECT_NEAR(r.mean_stretch, r.static_stretch, stretch_tolerance * r.static_stretch);
}

TEST(Rotation, SpinningFreeBarKeepsItsSpin) {
  SpinSpec s;
  const SpinResult r = spin(s);
  report("3 domains × 20 modes, exact forces", s, r);
  // Physics predicts 0.998 (the inertia of the stretched bar). The stretch: measured −0.1% of the
  // full mesh's steady state (the issue asks 10%).
  expect_kept(s, r, 0.99, 0.1);
  EXPECT_EQ(r.substeps, 0) << "10 rad/s turns 0.17 rad a step, under max_turn";
  // Without the correction: backward Euler's own loss of the domains' orbital motion.
  SpinSpec off = s;
  off.momentum = AngularMomentum::Solver;
  const SpinResult o = spin(off);
  report("  the solve alone", off, o);
  ASSERT_TRUE(o.ok) << o.message;
  EXPECT_LT(o.rate_ratio, 0.8);
  // Baselines: the two-step scheme keeps the paper's update (no correction, its damping is what
  // it shows); springs are internal, central forces and are corrected like the method.
  SpinSpec springs = s;
  springs.method = BodyMethod::Springs;
  const SpinResult sp = spin(springs);
  // (Its interface vertices are duplicated: the momenta measured on the body's own vertices
  // are the copies' average, so they are not kept exactly even though the simulated ones are.)
  report("  springs baseline (corrected)", springs, sp);
  ASSERT_TRUE(sp.ok) << sp.message;
  EXPECT_GT(sp.rate_ratio, 0.99);
  SpinSpec two = s;
  two.method = BodyMethod::TwoStep;
  const SpinResult tw = spin(two);
  report("  two-step baseline (uncorrected)", two, tw);
}

// One subspace domain: the same bar, the same checks. Without the spin modes its 20 modes hold
// only 54% of the stretch (measured −45.6%); with them +0.3% at 10 rad/s.
TEST(Rotation, SpinningSubspaceBarKeepsItsSpin) {
  for (double omega : {10.0, 40.0}) {
    SpinSpec s;
    s.method = BodyMethod::Subspace;
    s.omega = omega;
    const SpinResult r = spin(s);
    report("one subspace domain × 20 modes", s, r);
    ASSERT_TRUE(r.ok) << r.message;
    EXPECT_GE(r.rate_ratio, omega < 20 ? 0.99 : 0.95);
    EXPECT_LE(r.rate_ratio, 1.0);
    EXPECT_LT(r.L_drift, 1e-9);
    EXPECT_LT(r.p_drift, 1e-9);
    EXPECT_NEAR(r.mean_stretch, r.static_stretch, 0.1 * r.static_stretch);
    EXPECT_LT(r.energy_rise, 1e-6);
  }
}

// A slow turn (h|ω| = 0.017, under the correction's 0.02 bound) keeps the whole vector L, not
// only its length: with |L| alone the solve tilted it by 3.2e-6 rad over the second.
TEST(Rotation, SlowSpinKeepsTheDirectionOfL) {
  SpinSpec s;
  s.omega = 1.0;
  const SpinResult r = spin(s);
  report("3 domains × 20 modes, slow spin", s, r);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_LT(r.L_drift, 1e-12);
  EXPECT_LT(r.L_turn, 1e-12);
  EXPECT_LT(r.energy_change, 0.01);
  EXPECT_LT(r.p_drift, 1e-9);
}

TEST(Rotation, FastSpinTakesSubsteps) {
  // 40 rad/s is 38° a step at h = 1/60, where one linearised step fails its energy check in step
  // 12 (with 1, 2 or 3 Newton iterations): the world takes 4 substeps of h/4 a step while it
  // spins that fast (systems/world/spin_substeps.hpp). Physics predicts a spin of 0.968.
  SpinSpec s;
  s.omega = 40.0;
  const SpinResult r = spin(s);
  report("3 domains × 20 modes, exact forces", s, r);
  ASSERT_TRUE(r.ok) << r.message;
  EXPECT_EQ(r.substeps, 3 * 60);
  EXPECT_GE(r.rate_ratio, 0.95);
  EXPECT_LE(r.rate_ratio, 1.0);
  EXPECT_LT(r.L_drift, 1e-9);
  EXPECT_LT(r.p_drift, 1e-9);
  // The time-averaged stretch: measured −4.2% of the full mesh's steady state (the issue asks 10%).
  EXPECT_NEAR(r.mean_stretch, r.static_stretch, 0.1 * r.static_stretch);
  // The energy never rises. It drops once, in the first two steps, by the energy of the stretch
  // vibration the spin-up from the unstretched bar sets off, which backward Euler damps out
  // (h ω_axial > 1 even at h/8): for a linear rod spun at constant L that energy is the steady
  // state's elastic energy U* (the centrifugal work ½ω²ΔI is 2U*, of which U* stays stored). Measured:
  // −1.48% of E(0) against U* = 1.38%; after the second step the energy holds to 1e-5 of E(0).
  // The "within 1% of its start" cannot hold here for any scheme that damps that vibration.
  EXPECT_LT(r.energy_rise, 1e-6);
  EXPECT_NEAR(-r.energy_end / r.elastic_end, 1.0, 0.1);
  EXPECT_LT(r.energy_after_transient, 1e-4);
  std::printf("energy: rise %.1e, at 1 s %+.4f, elastic at 1 s %.4f (ratio %.3f), after the second step within %.1e of E(0)\n",
              r.energy_rise, r.energy_end, r.elastic_end, -r.energy_end / r.elastic_end, r.energy_after_transient);
  // Started at the full mesh's steady stretch instead (spinning rigidly there), little vibration
  // is set off and the energy stays within 1% of its start.
  SpinSpec st = s;
  st.start_stretched = true;
  const SpinResult rs = spin(st);
  report("  started at the steady stretch", st, rs);
  ASSERT_TRUE(rs.ok) << rs.message;
  EXPECT_LT(rs.energy_change, 0.01);
  EXPECT_LT(rs.L_drift, 1e-9);
  EXPECT_NEAR(rs.rate_ratio, 1.0, 0.01);
  EXPECT_NEAR(rs.mean_stretch, rs.static_stretch, 0.1 * rs.static_stretch);
}

// The spin modes ([body.basis] spin_modes, on by default for free bodies) carry the stretch: the
// paper's pool alone (20 modes and derivatives per domain) leaves the bar ~10% short of the full
// mesh's stretch at every spin rate (measured −9.9% at 2.5 rad/s, −10.4% at 10, −13.6% at 40),
// because the stretch is axial, high in the spectrum. With them −0.1% at 10 rad/s.
TEST(Rotation, SpinModesCarryTheStretch) {
  SpinSpec on;
  SpinSpec off = on;
  off.spin_modes = false;
  const SpinResult a = spin(on), b = spin(off);
  report("3 domains × 20 modes, spin modes", on, a);
  report("  the paper's pool alone", off, b);
  ASSERT_TRUE(a.ok && b.ok) << a.message << b.message;
  EXPECT_NEAR(a.mean_stretch, a.static_stretch, 0.02 * a.static_stretch);
  EXPECT_LT(b.mean_stretch, 0.95 * b.static_stretch);
  EXPECT_GT(b.rate_ratio, 0.99);  // the spin itself is kept either way
}

// Without the substeps (max_turn = 0) a bar spun at 30 rad/s, 0.5 rad a step, blows up slowly:
// a few percent a step, which the one-step energy bound lets through. The whole-run bound on the
// kinetic energy (the energy the run started from plus the work since) stops it; taken against
// the largest energy held so far, it had let the energy grow ×1,300 over 1 s.
TEST(Rotation, SlowBlowUpOfASingleStepSpinIsCaught) {
  SpinSpec s;
  s.omega = 30.0;
  s.max_turn = 0.0;
  const SpinResult r = spin(s);
  std::printf("30 rad/s in single steps: %s (energy grew to ×%.3g of its start before)\n", r.ok ? "ran 1 s" : r.message.c_str(),
              1.0 + r.energy_rise);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("exceeds the energy the run started from"), std::string::npos) << r.message;
  // With its substeps (the default) the same spin runs the second.
  s.max_turn = 0.2;
  const SpinResult d = spin(s);
  ASSERT_TRUE(d.ok) << d.message;
  EXPECT_LT(d.energy_rise, 1e-6);
}

// A state the user sets starts the whole-run bound again: the bar at rest (its run started from
// 0 J) given a 10 rad/s spin through set_state steps on; without the restart its kinetic energy
// would exceed the 0 J it started from at once.
TEST(Rotation, SetStateStartsTheEnergyBoundAgain) {
  auto mesh = unstructured_bar();
  ASSERT_TRUE(mesh);
  SpinSpec s;
  s.omega = 0.0;
  std::string err;
  auto w = test::make_world(spin_scene(s, mesh), &err);
  ASSERT_TRUE(w) << err;
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(w->step().ok());
  const Mat3X x = w->positions(0);
  const VecX& m = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
  const Vec3 c = x * m / m.sum();
  Mat3X v(3, x.cols());
  for (int k = 0; k < x.cols(); ++k) v.col(k) = Vec3(0, 0, 10.0).cross(x.col(k) - c);
  ASSERT_TRUE(w->set_state(0, x.reshaped(), v.reshaped()).ok());
  for (int k = 0; k < 30; ++k) {
    const StepStatus st = w->step();
    ASSERT_TRUE(st.ok()) << "step " << k << ": " << st.message;
  }
}

// The substeps are plain steps of h/k: 10 steps of 1/60 at 40 rad/s (4 substeps each) give the
// bits of 40 steps of 1/240 without substeps; and a user force held over a substepped step acts
// in every substep, so the momentum it gives is F h, not F h / k.
TEST(Rotation, SubstepsAreStepsOfHOverKAndKeepUserForces) {
  auto mesh = unstructured_bar();
  ASSERT_TRUE(mesh);
  SpinSpec s;
  s.omega = 40.0;
  SpinSpec fine = s;
  fine.h = 1.0 / 240.0;
  SceneDesc fine_scene = spin_scene(fine, mesh);
  fine_scene.settings.max_turn = 0.0;
  std::string err;
  auto a = test::make_world(spin_scene(s, mesh), &err);
  auto b = test::make_world(fine_scene, &err);
  ASSERT_TRUE(a && b) << err;
  for (int k = 0; k < 10; ++k) ASSERT_TRUE(a->step().ok());
  for (int k = 0; k < 40; ++k) ASSERT_TRUE(b->step().ok());
  EXPECT_EQ(a->stats().spin_substeps, 30);
  EXPECT_EQ(b->stats().spin_substeps, 0);
  EXPECT_TRUE((a->positions(0).array() == b->positions(0).array()).all())
      << "max difference " << (a->positions(0) - b->positions(0)).cwiseAbs().maxCoeff() << " m";
  // A push on one vertex for one (substepped) step.
  const VecX& m = a->registry().get<FemModel>(a->entity(0)).vertex_mass;
  auto momentum = [&] { return Vec3(a->velocities(0) * m); };
  const Vec3 p0 = momentum(), F(3.0, -2.0, 5.0);
  ASSERT_TRUE(a->apply_vertex_force(0, 7, F).ok());
  ASSERT_TRUE(a->step().ok());
  EXPECT_EQ(a->stats().spin_substeps, 33);
  const Vec3 dp = momentum() - p0;
  EXPECT_LT((dp - F * s.h).norm(), 1e-9 * (F * s.h).norm()) << "Δp = " << dp.transpose() << ", F h = " << (F * s.h).transpose();
}

TEST(Rotation, SpinningFreeBarWithCubatureKeepsItsSpin) {
  for (InterfaceCubature ic : {InterfaceCubature::Uniform, InterfaceCubature::Nonuniform}) {
    SpinSpec s;
    s.interface = ic;
    const SpinResult r = spin(s);
    report(ic == InterfaceCubature::Uniform ? "domain + uniform interface cubature" : "domain + non-uniform interface cubature", s, r);
    expect_kept(s, r, 0.99, 0.1);
    // At 40 rad/s in substeps, as with exact forces (FastSpinTakesSubsteps).
    s.omega = 40.0;
    const SpinResult f = spin(s);
    report("  the same at 40 rad/s", s, f);
    ASSERT_TRUE(f.ok) << f.message;
    EXPECT_GE(f.rate_ratio, 0.95);
    EXPECT_LT(f.L_drift, 1e-9);
    EXPECT_NEAR(f.mean_stretch, f.static_stretch, 0.1 * f.static_stretch);
    // The energy as with exact forces: it never rises, and its one drop is the start-up vibration's.
    EXPECT_LT(f.energy_rise, 1e-6);
    EXPECT_NEAR(-f.energy_end / f.elastic_end, 1.0, 0.1);
  }
}

// Body-frame angular velocity of a free rigid body, Euler's equations J ω̇ = (Jω) × ω, RK4.
Vec3 euler_step(const Mat3& J, const Mat3& Jinv, Vec3 w, double h, int substeps) {
  auto f = [&](const Vec3& x) { return Vec3(Jinv * (J * x).cross(x)); };
  const double dt = h / substeps;
  for (int i = 0; i < substeps; ++i) {
    const Vec3 k1 = f(w), k2 = f(w + 0.5 * dt * k1), k3 = f(w + 0.5 * dt * k2), k4 = f(w + dt * k3);
    w += dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
  }
  return w;
}

TEST(Rotation, TumblingArmadilloFollowsEulersEquations) {
  const auto path = test::shared_mesh_path("armadillo_pbd_4k/armadillo_4k.node");
  if (!path) GTEST_SKIP() << "../shared/data/meshes/armadillo_pbd_4k is absent (QUILT_SHARED_DIR)";
  SceneDesc scene;
  scene.path = "tumbling_armadillo.toml";
  scene.settings.dt = 1.0 / 60.0;
  scene.settings.gravity = Vec3::Zero();
  BodyDesc b;
  b.name = "armadillo";
  b.mesh.path = *path;
  b.initial.scale = 0.4;  // about 1 m tall
  b.method = BodyMethod::Multidomain;
  b.material = test::default_beam().material;
  b.has_domains = true;
  b.partition.method = PartitionMethod::Metis;
  b.partition.count = 4;
  b.basis.modes = 20;
  scene.bodies.push_back(b);
  std::string err;
  auto w = test::make_world(scene, &err);
  ASSERT_TRUE(w) << err;
  const VecX& m = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
  const Mat3X X0 = w->positions(0);
  const int n = static_cast<int>(X0.cols());
  const Vec3 c0 = X0 * m / m.sum();
  auto inertia = [&](const Mat3X& x, const Vec3& c) {
    Mat3 I = Mat3::Zero();
    for (int k = 0; k < n; ++k) {
      const Vec3 r = x.col(k) - c;
      I += m[k] * (r.squaredNorm() * Mat3::Identity() - r * r.transpose());
    }
    return I;
  };
  const Mat3 J = inertia(X0, c0), Jinv = J.inverse();
  // Mostly about the axis of largest inertia, 25° towards the smallest: a stable tumble well
  // away from the intermediate axis (whose motion is unstable and any error is amplified).
  const Eigen::SelfAdjointEigenSolver<Mat3> es(J);
  const Vec3 axis = std::cos(0.44) * es.eigenvectors().col(2) + std::sin(0.44) * es.eigenvectors().col(0);
  Vec3 w_ref = 3.0 * axis;
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) v.segment<3>(3 * k) = w_ref.cross(X0.col(k) - c0);
  ASSERT_TRUE(w->set_state(0, x, v));
  auto momentum = [&](const Mat3X& xx, const Mat3X& vv, const Vec3& c) {
    Vec3 L = Vec3::Zero();
    for (int k = 0; k < n; ++k) L += m[k] * (xx.col(k) - c).cross(vv.col(k));
    return L;
  };
  const double L0 = momentum(X0, w->velocities(0), c0).norm();
  double worst_angle = 0.0, worst_L = 0.0, worst_rate = 0.0;
  for (int s = 0; s < 60; ++s) {
    const StepStatus st = w->step();
    ASSERT_TRUE(st.ok()) << st.message;
    w_ref = euler_step(J, Jinv, w_ref, 1.0 / 60.0, 20);
    const Mat3X xx = w->positions(0), vv = w->velocities(0);
    const Vec3 c = xx * m / m.sum();
    const Vec3 L = momentum(xx, vv, c);
    // The body's frame: the rotation that best maps the rest shape onto the current one.
    Mat3 A = Mat3::Zero();
    for (int k = 0; k < n; ++k) A += m[k] * (xx.col(k) - c) * (X0.col(k) - c0).transpose();
    const Mat3 R = nearest_rotation(A);
    const Vec3 w_body = R.transpose() * inertia(xx, c).ldlt().solve(L);
    worst_angle = std::max(worst_angle, std::acos(std::clamp(w_body.normalized().dot(w_ref.normalized()), -1.0, 1.0)));
    worst_rate = std::max(worst_rate, std::abs(w_body.norm() / w_ref.norm() - 1.0));
    worst_L = std::max(worst_L, std::abs(L.norm() - L0) / L0);
  }
  std::printf("tumbling armadillo (%zu tets, 4 METIS domains, 3 rad/s): body-frame ω within %.3f° of Euler's equations "
              "(rate within %.2f%%), ||L|−|L0||/|L0| %.1e over 1 s\n",
              w->registry().get<TetMesh>(w->entity(0)).tets.size(), worst_angle * 180.0 / M_PI, 100 * worst_rate, worst_L);
  EXPECT_LT(worst_angle, 3.0 * M_PI / 180.0);
  EXPECT_LT(worst_L, 1e-9);
}

}  // namespace
}  // namespace quilt

