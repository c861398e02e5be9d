// World::step() allocates nothing once warmed up: the subspace methods (multidomain with exact
// forces and with cubature, one domain, two-step, springs), with and without contact and dynamic
// rigid bodies. Counted with malloc interposed in this executable (malloc_counter.cpp), so the
// libraries quilt calls (libgomp, Bullet, Eigen) are counted too. Not covered: method `full`,
// the offline reference (Eigen's SimplicialLDLT permutes into a fresh matrix at every
// factorization and CHOLMOD allocates its own workspace: 27 allocations per step on the
// cantilever), extra Newton iterations (`[solver] newton_iterations > 1`), attachments, and
// the steps in which a body falls asleep or wakes ([body.sleep]).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "quilt/quilt.hpp"
#include "tests/alloc/malloc_counter.hpp"

namespace quilt {
namespace {

long long allocations_per_steps(const std::string& scene, const std::vector<std::string>& overrides, int warm_up,
                                int steps, bool asleep) {
  Warnings warnings;
  auto world = World::load(QUILT_SOURCE_DIR "/assets/scenes/" + scene, overrides, warnings);
  EXPECT_TRUE(world.ok()) << (world.ok() ? "" : world.error().to_string());
  if (!world.ok()) return -1;
  World& w = *world.value();
  // Warm-up: workspaces and per-thread scratch grow to their size here, first contacts included.
  for (int i = 0; i < warm_up; ++i) EXPECT_FALSE(w.step().failed());
  EXPECT_EQ(w.asleep(0), asleep) << "after the warm-up";
  test::start_counting_allocations();
  for (int i = 0; i < steps; ++i)
    if (w.step().failed()) break;
  const long long n = test::stop_counting_allocations();
  EXPECT_EQ(w.asleep(0), asleep) << "after the counted steps";
  EXPECT_EQ(w.stats().failed_steps, 0);
  return n;
}

struct Case {
  const char* name;
  const char* scene;
  std::vector<std::string> overrides;
  int warm_up = 5;  ///< steps; past the first contact where the scene has one
  bool asleep = false;  ///< the first body sleeps through the counted steps
};

class StepAllocations : public testing::TestWithParam<Case> {};

TEST_P(StepAllocations, NoneAfterWarmUp) {
  const Case& c = GetParam();
  std::vector<std::string> o = c.overrides;
  o.push_back("simulation.bake_dir=\"" + std::string(QUILT_BINARY_DIR) + "/alloc-bakes\"");
  EXPECT_EQ(allocations_per_steps(c.scene, o, c.warm_up, 100, c.asleep), 0) << c.name << ": allocations in 100 steps";
}

INSTANTIATE_TEST_SUITE_P(
    Scenes, StepAllocations,
    testing::Values(Case{"beam_multidomain", "beam_two_domains.toml", {}, 5},
                    Case{"beam_cubature", "beam_two_domains.toml",
                         {"body.beam.cubature.domain=\"optimized\"", "body.beam.cubature.interface=\"uniform\"",
                          "body.beam.cubature.training_poses=8"}, 5},
                    Case{"beam_twostep", "beam_two_domains.toml", {"body.beam.method=\"twostep\""}, 5},
                    Case{"beam_springs", "beam_two_domains.toml",
                         {"body.beam.method=\"springs\"", "body.beam.coupling.spring_stiffness=1e6"}, 5},
                    Case{"beam3_subspace", "beam3_tet.toml", {"body.beam3.method=\"subspace\""}, 5},
                    Case{"hammock", "paper/hammock.toml", {}, 5},
                    // Awake throughout, and asleep (it sleeps after ~2 s; falling asleep and waking
                    // may allocate the first time, as the Asleep tags' pool grows).
                    Case{"drop_contact", "contact/drop.toml", {"body.block.sleep.enabled=false"}, 60},
                    Case{"drop_contact_asleep", "contact/drop.toml", {}, 400, true},
                    Case{"thrown_bar", "thrown_bar.toml", {}, 5},  // full tangent, block LU, momentum correction
                    Case{"hammock_box", "contact/box_on_hammock.toml", {}, 60}),
    [](const testing::TestParamInfo<Case>& i) { return std::string(i.param.name); });

}  // namespace
}  // namespace quilt
