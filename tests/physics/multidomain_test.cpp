// The unified one-step multi-domain method (DESIGN §2) against independent references: rigid
// motion and conservation laws, the structure of A, and full-space backward Euler (static and
// dynamic) with a basis that spans every motion of each domain, where the two must agree.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include <Eigen/Eigenvalues>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/static_solve.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

using test::BeamSpec;

std::unique_ptr<World> world_or_fail(const BeamSpec& spec) {
  std::string err;
  auto w = test::make_world(test::make_beam_scene(spec), &err);
  EXPECT_TRUE(w) << err;
  return w;
}

const SubspaceModel& model_of(World& w) { return w.registry().get<SubspaceModel>(w.entity(0)); }

double max_abs_q(World& w) {
  double m = 0.0;
  for (Entity d : model_of(w).domains) m = std::max(m, w.registry().get<ReducedState>(d).q.cwiseAbs().maxCoeff());
  return m;
}

// A free bar (0.4 m here keeps the meshes tiny) in two domains, no gravity.
BeamSpec free_bar() {
  BeamSpec b = test::default_beam();
  b.size = Vec3(0.4, 0.1, 0.1);
  b.cells = {8, 2, 2};
  b.cuts = {0.2};
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.dt = 0.01;
  b.modes = 12;
  return b;
}

TEST(Multidomain, UniformTranslationStaysUndeformedAndTranslatesExactly) {
  auto w = world_or_fail(free_bar());
  ASSERT_TRUE(w);
  const int n = w->vertex_count(0);
  const Mat3X X0 = w->positions(0);
  const Vec3 vel(0.3, -0.2, 0.1);
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) v.segment<3>(3 * k) = vel;
  ASSERT_TRUE(w->set_state(0, x, v));
  const Vec3 p0 = test::linear_momentum(*w);
  double worst_p = 0.0;
  for (int s = 0; s < 50; ++s) {
    ASSERT_TRUE(w->step().ok());
    worst_p = std::max(worst_p, (test::linear_momentum(*w) - p0).norm());
  }
  const Mat3X X = w->positions(0);
  const double t = 50 * 0.01;
  const double translation_error = (X - (X0.colwise() + vel * t)).cwiseAbs().maxCoeff();
  std::printf("uniform translation: max |q| %.2e, position error %.2e m, |Δp|/|p| %.2e\n", max_abs_q(*w),
              translation_error, worst_p / p0.norm());
  EXPECT_LT(max_abs_q(*w), 1e-12);
  EXPECT_LT(translation_error, 1e-12);
  EXPECT_LT(worst_p, 1e-10 * p0.norm());
}

struct SpinRun {
  Mat3X x;             // final positions
  double stretch = 0;  // final length along the bar's axis / rest length − 1
  double L_ratio = 0;  // |L(T)| / |L(0)| about the centre of mass
  double p_drift = 0;  // max |p(t) − p(0)| / |p(0)|
};

// Spin a free bar about an axis across it (ω mostly along z) with a drift velocity.
SpinRun spin(BeamSpec spec, double T) {
  auto w = world_or_fail(spec);
  SpinRun out;
  if (!w) return out;
  const int n = w->vertex_count(0);
  const Mat3X X0 = w->positions(0);
  const VecX& m = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
  const Vec3 com = X0 * m / m.sum();
  const Vec3 omega(0.0, 1.5, 5.0), drift(0.2, 0.0, 0.0);
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) v.segment<3>(3 * k) = drift + omega.cross(X0.col(k) - com);
  EXPECT_TRUE(w->set_state(0, x, v));
  auto L_about_com = [&] {
    const Mat3X xx = w->positions(0), vv = w->velocities(0);
    const Vec3 c = xx * m / m.sum();
    Vec3 L = Vec3::Zero();
    for (int k = 0; k < n; ++k) L += m[k] * (xx.col(k) - c).cross(vv.col(k));
    return L;
  };
  const Vec3 L0 = L_about_com(), p0 = test::linear_momentum(*w);
  const int steps = static_cast<int>(std::lround(T / spec.dt));
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = w->step();
    EXPECT_TRUE(st.ok()) << st.message;
    if (!st.ok()) break;
    out.p_drift = std::max(out.p_drift, (test::linear_momentum(*w) - p0).norm() / p0.norm());
  }
  out.x = w->positions(0);
  out.L_ratio = L_about_com().norm() / L0.norm();
  // Length: distance between the centroids of the two end faces.
  Vec3 a = Vec3::Zero(), b = Vec3::Zero();
  int na = 0, nb = 0;
  for (int k = 0; k < n; ++k) {
    if (X0(0, k) < 1e-9) a += out.x.col(k), ++na;
    if (X0(0, k) > spec.size.x() - 1e-9) b += out.x.col(k), ++nb;
  }
  out.stretch = (b / nb - a / na).norm() / spec.size.x() - 1.0;
  return out;
}

TEST(Multidomain, SpinningBodyStretchesLikeFullSpaceAndConservesMomentum) {
  BeamSpec md = free_bar();
  md.material.youngs_modulus = 1e5;
  md.material.poisson_ratio = 0.3;
  BeamSpec full = md;
  full.method = BodyMethod::Full;
  full.settings.newton_tolerance = 1e-10;
  const SpinRun f = spin(full, 1.0), d = spin(md, 1.0);
  const double diag = std::sqrt(0.4 * 0.4 + 0.02);
  const double rms = std::sqrt((d.x - f.x).colwise().squaredNorm().mean()) / diag;
  std::printf("spin 1 s, h = 0.01: stretch full %.4f%%, multidomain %.4f%%; RMS position difference %.3e of the diagonal\n"
              "  |L(1 s)|/|L0|: full %.4f, multidomain (paper inertia) %.4f; linear momentum drift %.2e (multidomain), %.2e (full)\n",
              100 * f.stretch, 100 * d.stretch, rms, f.L_ratio, d.L_ratio, d.p_drift, f.p_drift);
  EXPECT_GT(f.stretch, 1e-3);  // the centrifugal load is felt
  EXPECT_NEAR(d.stretch, f.stretch, 0.2 * f.stretch);
  EXPECT_LT(d.p_drift, 1e-10);
}

// The paper's matrix ([solver] tangent = "symmetric"); the full tangent is checked against
// finite differences in tangent_test.cpp.
TEST(Multidomain, UnifiedMatrixIsSymmetricPositiveDefinite) {
  BeamSpec spec = free_bar();
  spec.material.youngs_modulus = 1e5;
  spec.settings.tangent = TangentModel::Symmetric;
  spec.cuts = {0.13, 0.27};
  auto w = world_or_fail(spec);
  ASSERT_TRUE(w);
  const int n = w->vertex_count(0);
  const Mat3X X0 = w->positions(0);
  VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) {
    const double s = X0(0, k) / 0.4;
    x[3 * k + 2] += 0.05 * s * s;  // bent
    v.segment<3>(3 * k) = Vec3(0.0, 1.0, 4.0).cross(X0.col(k));
  }
  ASSERT_TRUE(w->set_state(0, x, v));
  for (int s = 0; s < 20; ++s) ASSERT_TRUE(w->step().ok());
  const MatX& A = w->registry().get<UnifiedSystem>(w->entity(0)).A;
  const double asym = (A - A.transpose()).norm() / A.norm();
  Eigen::SelfAdjointEigenSolver<MatX> eig(0.5 * (A + A.transpose()));
  const double lmin = eig.eigenvalues().minCoeff(), lmax = eig.eigenvalues().maxCoeff();
  std::printf("A (%d unknowns, 3 domains): asymmetry %.2e, eigenvalues %.3e .. %.3e\n",
              static_cast<int>(A.rows()), asym, lmin, lmax);
  EXPECT_LT(asym, 1e-12);
  EXPECT_GT(lmin, 0.0);
}

// ---- Consistency with full space: a basis spanning every motion of each domain.

BeamSpec complete_beam() {
  BeamSpec b = test::default_beam();
  b.cells = {4, 1, 1};
  b.basis = BasisMethod::Complete;
  b.dt = 1.0 / 90.0;
  return b;
}

TEST(Multidomain, CompleteBasisStaticEquilibriumEqualsFullSpace) {
  BeamSpec spec = complete_beam();
  spec.damping.alpha = 20.0;
  spec.dt = 0.05;
  auto w = world_or_fail(spec);
  ASSERT_TRUE(w);
  for (int s = 0; s < 1500; ++s) ASSERT_TRUE(w->step().ok());
  const Mat3X x_md = w->positions(0);

  // Independent reference: the full-space static solve on the same mesh and load.
  const FemModel& fem = w->registry().get<FemModel>(w->entity(0));
  const Pins& pins = w->registry().get<Pins>(w->entity(0));
  const int n = w->vertex_count(0);
  VecX f_ext(3 * n);
  for (int k = 0; k < n; ++k) f_ext.segment<3>(3 * k) = fem.vertex_mass[k] * spec.gravity;
  StaticSettings ss;
  ss.tolerance = 1e-12;
  ss.load_steps = 4;
  auto st = solve_static(*fem.assembly, pins, f_ext, ss);
  ASSERT_TRUE(st.ok()) << st.error().to_string();
  const Mat3X x_ref = Eigen::Map<const Mat3X>(st->x.data(), 3, n);
  const Mat3X X0 = Eigen::Map<const Mat3X>(fem.assembly->rest_x.data(), 3, n);
  const double sag = (x_ref - X0).cwiseAbs().maxCoeff();
  const double err = (x_md - x_ref).cwiseAbs().maxCoeff();
  std::printf("complete basis, damped out: max |x_md − x_static| = %.3e m against a sag of %.4f m (%.2e)\n", err, sag, err / sag);
  EXPECT_LT(err, 1e-7 * sag);
}

// Max over time of |tip_md − tip_full| / peak |tip_full − rest| over `T` seconds.
struct TipCompare {
  double error = 0.0;   // relative to peak
  double peak = 0.0;    // m
};

std::vector<Vec3> tip_trajectory(const BeamSpec& spec, double T, bool* ok = nullptr) {
  auto w = world_or_fail(spec);
  std::vector<Vec3> out;
  if (!w) return out;
  out.push_back(w->probe_samples()[0].position);  // rest
  const int steps = static_cast<int>(std::lround(T / spec.dt));
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = w->step();
    if (!st.ok()) {
      if (ok) *ok = false;
      ADD_FAILURE() << st.message;
      break;
    }
    out.push_back(w->probe_samples()[0].position);
  }
  return out;
}

// Trajectories start with the rest position.
TipCompare compare_tips(const std::vector<Vec3>& md, const std::vector<Vec3>& ref) {
  TipCompare c;
  const Vec3 rest = ref.front();
  for (const Vec3& p : ref) c.peak = std::max(c.peak, (p - rest).norm());
  double e = 0.0;
  for (std::size_t i = 0; i < std::min(md.size(), ref.size()); ++i) e = std::max(e, (md[i] - ref[i]).norm());
  if (md.size() < ref.size()) e = INFINITY;
  c.error = e / c.peak;
  return c;
}

TEST(Multidomain, CompleteBasisSmallAmplitudeDynamicsEqualsFullSpace) {
  double previous = INFINITY;
  for (double scale : {1.0, 5e-3, 5e-4}) {
    BeamSpec md = complete_beam();
    md.gravity *= scale;
    BeamSpec full = md;
    full.method = BodyMethod::Full;
    full.settings.newton_tolerance = 1e-12;
    const TipCompare c = compare_tips(tip_trajectory(md, 1.0), tip_trajectory(full, 1.0));
    std::printf("complete basis, gravity × %g: peak tip displacement %.3e m (%.3f%% of the length), max tip difference %.3e of the peak\n",
                scale, c.peak, 100 * c.peak, c.error);
    if (scale < 1.0) {
      EXPECT_LT(c.peak, 1e-3);       // the small-amplitude regime of the issue
      EXPECT_LT(c.error, 1e-3);
      EXPECT_LT(c.error, previous);  // and it shrinks with the amplitude
    }
    previous = c.error;
  }
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// Released from a squash to 20% of its length (stable Neo-Hookean, no gravity, free), a reduced
// body either recovers or its blow-up is reported as a failed step — never left to fly apart.
// (Before the kinetic-energy bound of stability_check, every method in domains flew 36–145
// lengths apart within 0.05 s with each step passing the one-step energy check.)
TEST(Stability, SquashedBodyRecoversOrIsReported) {
  for (BodyMethod method : {BodyMethod::Subspace, BodyMethod::Multidomain}) {
    test::BeamSpec b = test::default_beam();
    b.cells = {10, 2, 2};
    b.method = method;
    b.cuts = method == BodyMethod::Subspace ? std::vector<double>{} : std::vector<double>{0.5};
    b.clamped = false;
    b.gravity = Vec3::Zero();
    b.material.model = MaterialModel::NeoHookean;
    b.material.youngs_modulus = 1e6;
    b.material.poisson_ratio = 0.3;
    b.modes = 12;
    b.dt = 1.0 / 60.0;
    std::string err;
    auto w = test::make_world(test::make_beam_scene(b), &err);
    ASSERT_TRUE(w) << err;
    Mat3X x = w->positions(0);
    const Vec3 c = x.rowwise().mean();
    for (int k = 0; k < x.cols(); ++k) x(0, k) = c.x() + 0.2 * (x(0, k) - c.x());
    ASSERT_TRUE(w->set_state(0, Eigen::Map<const VecX>(x.data(), x.size()), VecX::Zero(x.size())));
    int failed_at = -1;
    double farthest = 0.0;
    std::string message;
    for (int s = 0; s < 120 && failed_at < 0; ++s) {
      const StepStatus st = w->step();
      if (st.failed()) {
        failed_at = s;
        message = st.message;
        break;
      }
      farthest = std::max(farthest, (w->positions(0).colwise() - c).colwise().norm().maxCoeff());
    }
    std::printf("[ %s ] %s; farthest vertex %.3g m from the centre\n", std::string(to_string(method)).c_str(),
                failed_at < 0 ? "recovered (no failed step)" : ("failed at step " + std::to_string(failed_at) + ": " + message).c_str(),
                farthest);
    EXPECT_LT(farthest, 10.0) << "the body flew apart and no step failed";
    if (failed_at >= 0) {  // reported by the energy bounds or the deformation bound
      EXPECT_TRUE(message.find("energy") != std::string::npos || message.find("deformed by") != std::string::npos)
          << message;
    }
  }
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// More Newton iterations on a fast-spinning free bar (20 rad/s, h = 1/60) must not be mistaken
// for an instability: the energy check uses the energy at the step end once Newton iterated.
// (With the step-start quadratic model, 2 and 3 iterations failed the first step, 172 → 427 J.)
TEST(Stability, NewtonIterationsOnAFastSpinAreNotFlagged) {
  for (int iterations : {1, 2, 3}) {
    test::BeamSpec b = test::default_beam();
    b.cells = {10, 2, 2};
    b.clamped = false;
    b.gravity = Vec3::Zero();
    b.material.youngs_modulus = 1e6;
    b.modes = 12;
    b.dt = 1.0 / 60.0;
    b.settings.newton_iterations = iterations;
    SceneDesc scene = test::make_beam_scene(b);
    scene.bodies[0].initial.angular_velocity = Vec3(0, 0, 20);
    std::string err;
    auto w = test::make_world(scene, &err);
    ASSERT_TRUE(w) << err;
    const double L0 = test::angular_momentum(*w).norm();
    for (int s = 0; s < 60; ++s) {
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << iterations << " iterations, step " << s << ": " << st.message;
    }
    std::printf("[ %d Newton iterations ] |L(1 s)|/|L0| = %.3f\n", iterations, test::angular_momentum(*w).norm() / L0);
  }
}

}  // namespace
}  // namespace quilt
