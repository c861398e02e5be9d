// A body large enough that reconstructing all its vertices runs on OpenMP workers (more than
// 20,000 vertices). The workers once read their own, empty, thread_local list of domains and
// segfaulted: every multidomain or subspace body of that size crashed when its state was set
// (an initial velocity, World::set_state), e.g. the paper's armadillo at load.
#include <gtest/gtest.h>
#include <omp.h>

#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"

namespace quilt {
namespace {

TEST(LargeBody, InitialVelocityOfA24kVertexSubspaceBodyIsReconstructedOnEveryThread) {
  auto scene = parse_scene(R"(
[simulation]
gravity = [0, 0, 0]
[[body]]
name = "big"
mesh = { box = [1.0, 1.0, 1.0], cells = [28, 28, 28] }
method = "subspace"
modes = 2
[body.basis]
method = "linear"
linear_modes = 2
[body.material]
youngs_modulus = 1e5
[body.initial]
velocity = [0, 0, 1]
)",
                           "/tmp/large_body/scene.toml");
  ASSERT_TRUE(scene.ok()) << scene.error().to_string();
  scene->bake_dir.clear();
  if (omp_get_max_threads() < 2) GTEST_SKIP() << "needs two OpenMP threads to reach the parallel loop";
  Warnings w;
  auto world = World::create(scene.value(), w);
  ASSERT_TRUE(world.ok()) << world.error().to_string();
  ASSERT_EQ((*world)->vertex_count(0), 29 * 29 * 29);
  // A free body's translation is rigid motion, which its domain represents exactly.
  const Mat3X v = (*world)->velocities(0);
  EXPECT_LT((v.colwise() - Vec3(0, 0, 1)).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_FALSE((*world)->step().failed());
}

}  // namespace
}  // namespace quilt
