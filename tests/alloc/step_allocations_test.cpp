// World::step() allocates nothing once warmed up: the subspace methods (multidomain with exact
// forces and with cubature, one domain, two-step, springs), with and without contact and dynamic
// rigid bodies. Counted with malloc interposed in this executable (malloc_counter.cpp), so the
// libraries quilt calls (libgomp, Bullet, Eigen) are counted too. Method `full` is covered with
// the LDLᵀ backend (bodies below 30K unknowns); CHOLMOD allocates inside SuiteSparse at every
// factorization (sparse_cholesky.hpp), so full-space bodies above that size, and bodies whose
// unified system goes to CHOLMOD (reduced_solver = "cholmod", or full-space domains only),
// still allocate; a body with a full-space layer goes to the Schur complement, which does not. Not covered: the steps in which a body falls asleep or wakes ([body.sleep]) and
// the first contact past the capacity reserved at creation (it grows once, then holds).
#include <gtest/gtest.h>

#include <fstream>
#include <string>
#include <vector>

#include "quilt/quilt.hpp"
#include "tests/alloc/malloc_counter.hpp"

namespace quilt {
namespace {

long long allocations_per_steps(const std::string& path, const std::vector<std::string>& overrides, int warm_up,
                                int steps, bool asleep) {
  Warnings warnings;
  auto world = World::load(path, overrides, warnings);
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
  const char* scene;  ///< under assets/scenes, or (with a newline in it) the scene's own text
  std::vector<std::string> overrides;
  int warm_up = 5;  ///< steps; past the first contact where the scene has one
  bool asleep = false;  ///< the first body sleeps through the counted steps
};

// A bar with one end attached to a Bullet box: a two-domain bar dragged sideways by a dynamic
// box (springs in the unified solve, the box's reaction sent to Bullet), or a full-space bar
// hanging from a static one (a dynamic box would be coupled explicitly there, which its load
// warning says is unstable with these springs).
std::string attached_bar(const char* method, bool dynamic) {
  return std::string("[simulation]\ndt = 0.011111111111111112\n") + (dynamic ? "gravity = [0, 0, 0]\n" : "") +
         "[[body]]\nname = \"bar\"\nmethod = \"" + method +
         "\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2], origin = [0, -0.05, 0.5] }\nmodes = 10\n"
         "[body.material]\nyoungs_modulus = 2e5\npoisson_ratio = 0.3\n"
         "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.2]]\n"
         "[body.contact]\nenabled = false\n"
         "[[body.attachments]]\nbox = [[-0.01, -1, -1], [0.051, 1, 2]]\nrigid = \"holder\"\n"
         "[[rigid]]\nname = \"holder\"\nshape = \"box\"\nhalf_extents = [0.05, 0.05, 0.05]\n"
         "position = [-0.05, 0, 0.55]\n" + (dynamic ? "mass = 1.0\nvelocity = [0, 1.0, 0]\n" : "");
}
const std::string kAttachedDomains = attached_bar("multidomain", true);
const std::string kAttachedFull = attached_bar("full", false);

class StepAllocations : public testing::TestWithParam<Case> {};

TEST_P(StepAllocations, NoneAfterWarmUp) {
  const Case& c = GetParam();
  std::vector<std::string> o = c.overrides;
  o.push_back("simulation.bake_dir=\"" + std::string(QUILT_BINARY_DIR) + "/alloc-bakes\"");
  std::string path = QUILT_SOURCE_DIR "/assets/scenes/" + std::string(c.scene);
  if (std::string(c.scene).find('\n') != std::string::npos) {
    path = std::string(QUILT_BINARY_DIR) + "/alloc_" + c.name + ".toml";
    std::ofstream(path) << c.scene;
  }
  EXPECT_EQ(allocations_per_steps(path, o, c.warm_up, 100, c.asleep), 0) << c.name << ": allocations in 100 steps";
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
                    Case{"beam_newton3", "beam_two_domains.toml", {"solver.newton_iterations=3"}, 5},
                    Case{"beam_newton3_cubature", "beam_two_domains.toml",
                         {"solver.newton_iterations=3", "body.beam.cubature.domain=\"optimized\"",
                          "body.beam.cubature.interface=\"uniform\"", "body.beam.cubature.training_poses=8"}, 5},
                    Case{"cantilever_full", "cantilever.toml", {}, 5},
                    Case{"attached_domains", kAttachedDomains.c_str(), {}, 5},
                    Case{"attached_full", kAttachedFull.c_str(), {}, 5},
                    Case{"hammock", "paper/hammock.toml", {}, 5},
                    // A full-space layer: sparse pattern passes, Schur complement, two Newton iterations.
                    Case{"beam_full_space", "paper/beam_full_space.toml", {}, 5},
                    // Awake throughout, and asleep (it sleeps after ~2 s; falling asleep and waking
                    // may allocate the first time, as the Asleep tags' pool grows).
                    Case{"drop_contact", "contact/drop.toml", {"body.block.sleep.enabled=false"}, 60},
                    Case{"drop_contact_asleep", "contact/drop.toml", {}, 400, true},
                    Case{"thrown_bar", "thrown_bar.toml", {}, 5},  // full tangent, block LU, momentum correction
                    Case{"hammock_box", "contact/box_on_hammock.toml", {}, 60}),
    [](const testing::TestParamInfo<Case>& i) { return std::string(i.param.name); });

}  // namespace
}  // namespace quilt
