// Bake caches are found by what they hold, not by the scene file (issue 15): a copy of a scene,
// or a variant that changes only what the bases and rules do not depend on (steps, probes,
// gravity, the camera), reuses both files; a change to the body (material, pins, partition,
// modes) or to the cubature settings gets files of its own and leaves the old ones alone.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include "quilt/components/partition.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

const char* kScene = R"(
[simulation]
dt = 0.01
steps = 10
gravity = [0, 0, -9.81]
bake_dir = "bakes"
[[body]]
name = "bar"
mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }
method = "multidomain"
modes = 4
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[body.cubature]
domain = "optimized"
interface = "uniform"
training_poses = 4
[body.material]
youngs_modulus = 1e5
[[body.pins]]
box = [[-0.001, -1, -1], [0.001, 1, 1]]
[[body.probes]]
name = "tip"
point = [0.4, 0.05, 0.05]
)";

struct Built {
  BakeFiles files;
  bool bases_from_cache = false;
  bool ok = false;
};

Built build(const std::string& scene_path, const std::vector<std::string>& sets) {
  Built out;
  Warnings w;
  auto world = World::load(scene_path, sets, w);
  EXPECT_TRUE(world.ok()) << world.error().to_string();
  if (!world.ok()) return out;
  out.files = (*world)->bake_files(0);
  out.bases_from_cache = (*world)->registry().get<BakeReport>((*world)->entity(0)).from_cache;
  out.ok = true;
  return out;
}

class BakeNames : public ::testing::Test {
 protected:
  void SetUp() override {
    // One folder per test: ctest runs them in parallel processes.
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = test::scratch_dir(std::string("bake_names/") + info->name());
    fs::remove_all(fs::path(dir_) / "bakes");
    for (const char* name : {"a.toml", "copy_of_a.toml"}) std::ofstream(fs::path(dir_) / name) << kScene;
    first_ = build(path("a.toml"), {});
    ASSERT_TRUE(first_.ok);
    ASSERT_FALSE(first_.bases_from_cache);
  }
  std::string path(const char* name) const { return (fs::path(dir_) / name).string(); }
  bool exists(const std::string& file) const { return fs::exists(fs::path(dir_) / "bakes" / file); }
  std::string dir_;
  Built first_;
};

TEST_F(BakeNames, NamesAreTheBodysAndItsContentKey) {
  EXPECT_EQ(first_.files.directory, (fs::path(dir_) / "bakes").string());
  EXPECT_EQ(first_.files.bases.rfind("bar.", 0), 0u) << first_.files.bases;
  EXPECT_EQ(first_.files.bases.size(), std::string("bar.").size() + 16 + std::string(".qbake").size());
  EXPECT_EQ(first_.files.cubature.substr(first_.files.cubature.size() - 5), ".qcub");
  EXPECT_TRUE(exists(first_.files.bases));
  EXPECT_TRUE(exists(first_.files.cubature));
}

TEST_F(BakeNames, ACopyOrAVariantThatLeavesTheBodyAloneReusesTheBake) {
  const Built copy = build(path("copy_of_a.toml"), {});
  EXPECT_TRUE(copy.bases_from_cache);
  EXPECT_EQ(copy.files.bases, first_.files.bases);
  EXPECT_EQ(copy.files.cubature, first_.files.cubature);
  const Built variant = build(path("a.toml"), {"simulation.steps=500", "simulation.gravity=[0, -9.81, 0]",
                                               "body.bar.probes=[{name = \"mid\", point = [0.2, 0.05, 0.05]}]"});
  EXPECT_TRUE(variant.bases_from_cache);
  EXPECT_EQ(variant.files.bases, first_.files.bases);
  EXPECT_EQ(variant.files.cubature, first_.files.cubature);
  EXPECT_EQ(std::distance(fs::directory_iterator(fs::path(dir_) / "bakes"), fs::directory_iterator{}), 2)
      << "nothing else was written";
}

TEST_F(BakeNames, ABodyChangeGetsFilesOfItsOwnAndKeepsTheOldOnes) {
  const Built stiffer = build(path("a.toml"), {"body.bar.material.youngs_modulus=2e5"});
  EXPECT_FALSE(stiffer.bases_from_cache);
  EXPECT_NE(stiffer.files.bases, first_.files.bases);
  EXPECT_NE(stiffer.files.cubature, first_.files.cubature);
  const Built more_modes = build(path("a.toml"), {"body.bar.modes=5"});
  EXPECT_NE(more_modes.files.bases, first_.files.bases);
  const Built other_rule = build(path("a.toml"), {"body.bar.cubature.samples=3"});
  EXPECT_TRUE(other_rule.bases_from_cache) << "the bases do not depend on the rules";
  EXPECT_EQ(other_rule.files.bases, first_.files.bases);
  EXPECT_NE(other_rule.files.cubature, first_.files.cubature);
  const Built full_space = build(path("a.toml"), {"body.bar.cubature.training=\"full_space\""});
  EXPECT_NE(full_space.files.cubature, first_.files.cubature);
  for (const Built* b : {&stiffer, &more_modes, &other_rule, &full_space}) {
    EXPECT_TRUE(exists(b->files.bases));
    EXPECT_TRUE(exists(b->files.cubature));
  }
  EXPECT_TRUE(exists(first_.files.bases));
  EXPECT_TRUE(exists(first_.files.cubature));
  // And the first scene still finds its own.
  EXPECT_TRUE(build(path("a.toml"), {}).bases_from_cache);
}

}  // namespace
}  // namespace quilt
