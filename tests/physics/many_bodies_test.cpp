// Several bodies in domains stepped side by side ([simulation] parallel = "bodies") or one
// after another, each spread over its own domains ("domains"): the same bits either way, and
// the same bits as each body stepped alone in its own world. A body's arithmetic must not
// depend on which thread runs it or on which other bodies share the step.
#include <gtest/gtest.h>
#include <omp.h>

#include "tests/support/domain_scenes.hpp"

namespace quilt::test {
namespace {

// Four 2880-tet beams in three plane domains (above kParallelBodyElements, so a body alone
// is spread over its domains), each pushed differently so a mix-up of bodies shows.
SceneDesc four_beams(BodyParallelism mode, int only = -1) {
  BeamSpec spec = default_beam();
  spec.cells = {30, 4, 4};
  spec.cuts = {0.33, 0.66};
  spec.modes = 10;
  spec.linear_modes = 8;
  SceneDesc base = make_beam_scene(spec);
  SceneDesc s = base;
  s.settings.parallel = mode;
  s.bodies.clear();
  for (int k = 0; k < 4; ++k) {
    if (only >= 0 && k != only) continue;
    BodyDesc b = base.bodies[0];
    const Vec3 shift(0.0, 0.5 * k, 0.0);
    b.name = "beam" + std::to_string(k);
    b.initial.translation = shift;
    b.initial.velocity = Vec3(0.0, 0.05 * k, 0.2 * (k + 1));
    for (PinDesc& p : b.pins) p.box_min += shift, p.box_max += shift;
    for (ProbeDesc& p : b.probes) p.point += shift;
    s.bodies.push_back(b);
  }
  return s;
}

std::vector<Mat3X> run(const SceneDesc& scene, int steps) {
  std::string error;
  auto world = make_world(scene, &error);
  EXPECT_TRUE(world) << error;
  if (!world) return {};
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = world->step();
    EXPECT_TRUE(st.ok()) << st.message;
  }
  std::vector<Mat3X> x;
  for (BodyId b : world->body_ids()) x.push_back(world->positions(b));
  return x;
}

TEST(ManyBodies, SideBySideGivesTheSameBitsAsOneAfterAnotherAndAsAlone) {
  if (omp_get_max_threads() < 2) GTEST_SKIP() << "needs 2 OpenMP threads (OMP_NUM_THREADS) to compare the two ways";
  constexpr int kSteps = 12;
  const auto inside = run(four_beams(BodyParallelism::Domains), kSteps);
  const auto across = run(four_beams(BodyParallelism::Bodies), kSteps);
  const auto automatic = run(four_beams(BodyParallelism::Auto), kSteps);
  ASSERT_EQ(inside.size(), 4u);
  ASSERT_EQ(across.size(), 4u);
  ASSERT_EQ(automatic.size(), 4u);
  for (int k = 0; k < 4; ++k) {
    EXPECT_TRUE((inside[k].array() == across[k].array()).all()) << "body " << k << ": across differs from inside by "
                                                                  << (inside[k] - across[k]).cwiseAbs().maxCoeff();
    EXPECT_TRUE((inside[k].array() == automatic[k].array()).all()) << "body " << k;
  }
  // The bodies really moved apart from one another (each its own push), so a swap would show.
  EXPECT_GT((inside[0] - (inside[3].colwise() - Vec3(0.0, 1.5, 0.0))).cwiseAbs().maxCoeff(), 1e-3);
  const auto alone = run(four_beams(BodyParallelism::Auto, 2), kSteps);
  ASSERT_EQ(alone.size(), 1u);
  EXPECT_TRUE((alone[0].array() == across[2].array()).all())
      << "body 2 alone differs by " << (alone[0] - across[2]).cwiseAbs().maxCoeff();
}

}  // namespace
}  // namespace quilt::test
