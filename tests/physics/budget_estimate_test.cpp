// The budget search's linearised error estimate (systems/world/budget_estimate.hpp) against
// independent full-space runs: on the full-space trajectory itself it sees no defect; for a
// reduced run in the linear regime it predicts the error field the full-space run measures,
// vertex by vertex; at the budget protocol's load level it stays within a few tens of percent.
#include <gtest/gtest.h>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "systems/world/budget_estimate.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

VecX flat(const Mat3X& x) { return Eigen::Map<const VecX>(x.data(), x.size()); }

struct Runs {
  std::vector<Mat3X> full, reduced;
  FemModel fem;
  Pins pins;
  VecX gravity_force;
  double h = 0.0, diagonal = 1.0;
};

// The clamped beam sagging from rest under `g` for `steps` steps in full space and with one
// domain of `modes` modes.
Runs sag_runs(double g, int modes, int steps, int newton = 1) {
  test::BeamSpec spec = test::default_beam();
  spec.cuts = {};
  spec.modes = modes;
  spec.linear_modes = modes;
  spec.gravity = Vec3(0.0, 0.0, -g);
  SceneDesc reduced_scene = test::make_beam_scene(spec);
  reduced_scene.bodies[0].newton_iterations = newton;
  const SceneDesc full_scene = test::full_space_twin(reduced_scene);
  std::string error;
  auto full = test::make_world(full_scene, &error);
  auto reduced = test::make_world(reduced_scene, &error);
  EXPECT_TRUE(full && reduced) << error;
  Runs r;
  if (!full || !reduced) return r;
  const Registry& reg = full->registry();
  r.fem = reg.get<FemModel>(full->entity(0));
  r.pins = reg.get<Pins>(full->entity(0));
  r.h = spec.dt;
  const Mat3X rest = full->positions(0);
  r.diagonal = (rest.rowwise().maxCoeff() - rest.rowwise().minCoeff()).norm();
  r.gravity_force.resize(3 * rest.cols());
  for (Eigen::Index v = 0; v < rest.cols(); ++v) r.gravity_force.segment<3>(3 * v) = r.fem.vertex_mass[v] * spec.gravity;
  for (int s = 0; s < steps; ++s) {
    EXPECT_FALSE(full->step().failed());
    EXPECT_FALSE(reduced->step().failed());
    r.full.push_back(full->positions(0));
    r.reduced.push_back(reduced->positions(0));
  }
  return r;
}

struct Comparison {
  double measured = 0.0;   ///< RMS over steps and vertices of ‖x_full − x_reduced‖, / diagonal
  double estimated = 0.0;  ///< the same for the estimate
  double field = 0.0;      ///< RMS of ‖e_est − e_measured‖ over RMS of ‖e_measured‖
};

Comparison compare(const Runs& r, const std::vector<Mat3X>& observed) {
  LinearizedErrorEstimate est(r.fem, r.pins, r.h, r.fem.assembly->rest_x);
  double m2 = 0.0, d2 = 0.0;
  for (std::size_t s = 0; s < observed.size(); ++s) {
    EXPECT_TRUE(est.observe(flat(observed[s]), r.gravity_force));
    const VecX measured = flat(r.full[s] - observed[s]);
    m2 += measured.squaredNorm();
    d2 += (est.error() - measured).squaredNorm();
  }
  const double n = static_cast<double>(observed.size()) * observed[0].cols();
  Comparison c;
  c.measured = std::sqrt(m2 / n) / r.diagonal;
  c.estimated = std::sqrt(est.sum_squared_error() / n) / r.diagonal;
  c.field = m2 > 0.0 ? std::sqrt(d2 / m2) : 0.0;
  return c;
}

TEST(BudgetEstimate, TheFullSpaceRunHasNoDefect) {
  const Runs r = sag_runs(9.81, 6, 40);
  ASSERT_FALSE(r.full.empty());
  const Comparison c = compare(r, r.full);
  // Full space stops at a relative residual of 1e-6: what is left is that, not the sag (0.3%
  // of the diagonal at the tip).
  EXPECT_LT(c.estimated, 1e-8);
}

TEST(BudgetEstimate, PredictsTheMeasuredErrorFieldInTheLinearRegime) {
  // g/1000: displacements of about 1e-6 of the diagonal, where StVK is linear to 1e-5 and the
  // estimate is exact up to that and the full-space Newton tolerance.
  const Runs r = sag_runs(9.81e-3, 4, 40);
  ASSERT_FALSE(r.full.empty());
  const Comparison c = compare(r, r.reduced);
  std::printf("linear regime: measured %.4e, estimated %.4e, field error %.2e\n", c.measured, c.estimated, c.field);
  EXPECT_GT(c.measured, 0.0);
  EXPECT_NEAR(c.estimated / c.measured, 1.0, 1e-3);
  EXPECT_LT(c.field, 1e-3);
}

TEST(BudgetEstimate, CorrectsAConvergedReducedRunAtTheProtocolsLoadLevel) {
  // 2 g of sag, the protocol's largest load: the tip drops 3% of the diagonal and turns. For
  // reduced runs with three Newton iterations (the estimated reference's), the estimated field
  // is within a few percent of the measured one, so the corrected run is ~30× closer to full
  // space. (One-iteration runs are estimated to 20–30% only — measured 0.27/0.22/0.31 at 4/8/16
  // modes — which is why the search measures candidates against a corrected reference rather
  // than estimating each.)
  for (int modes : {8, 16}) {
    const Runs r = sag_runs(2.0 * 9.81, modes, 60, 3);
    ASSERT_FALSE(r.full.empty());
    const Comparison c = compare(r, r.reduced);
    std::printf("2 g, %d modes, 3 Newton: measured %.4e, estimated %.4e, field error %.3f\n", modes, c.measured, c.estimated, c.field);
    EXPECT_GT(c.measured, 1e-4);
    EXPECT_NEAR(c.estimated / c.measured, 1.0, 0.05);
    EXPECT_LT(c.field, 0.1);
  }
}

TEST(BudgetEstimate, ConjugateGradientsOnTheLastFactorizationMatchAFactorizationEveryStep) {
  // 2 g on 8 modes with one Newton step: the tangent changes from step to step, the estimate's
  // CG solves run on a stale factorization, and must give the error field of an exact solve.
  const Runs r = sag_runs(2.0 * 9.81, 8, 60, 1);
  ASSERT_FALSE(r.full.empty());
  LinearizedErrorEstimate cg(r.fem, r.pins, r.h, r.fem.assembly->rest_x);
  LinearizedErrorEstimate exact(r.fem, r.pins, r.h, r.fem.assembly->rest_x);
  exact.factor_every_step(true);
  double worst = 0.0;
  for (const Mat3X& x : r.reduced) {
    ASSERT_TRUE(cg.observe(flat(x), r.gravity_force));
    ASSERT_TRUE(exact.observe(flat(x), r.gravity_force));
    worst = std::max(worst, (cg.error() - exact.error()).norm() / exact.error().norm());
  }
  std::printf("60 steps: %d factorizations and %d CG iterations against 60 factorizations; largest relative difference %.2e\n",
              cg.factorizations(), cg.cg_iterations(), worst);
  EXPECT_EQ(exact.factorizations(), 60);
  EXPECT_LT(cg.factorizations(), 10);
  // CG stops at a relative residual of kCgTolerance (1e-5): the field follows to about that
  // (1.2e-5 measured), far inside the linearisation's own few percent.
  EXPECT_LT(worst, 10.0 * LinearizedErrorEstimate::kCgTolerance);
}

}  // namespace
}  // namespace quilt
