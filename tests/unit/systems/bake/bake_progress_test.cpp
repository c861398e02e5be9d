// The bake's progress reaches the caller during cubature training too (issue 15: the bar sat at
// 0% for the whole full-space training, which is most of a large body's bake).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"
#include "systems/bake/cubature_bake.hpp"

namespace quilt {
namespace {

TEST(BakeProgress, TrainingPosesMoveTheBarBeforeTheRulesAreFitted) {
  const std::string text = R"(
[[body]]
name = "bar"
mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }
method = "multidomain"
modes = 4
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[body.cubature]
interface = "uniform"
training_poses = 5
seed = 77
[body.material]
youngs_modulus = 1e5
[[body.pins]]
box = [[-0.001, -1, -1], [0.001, 1, 1]]
)";
  auto scene = parse_scene(text, "/tmp/bake_progress/scene.toml");
  ASSERT_TRUE(scene.ok()) << scene.error().to_string();
  scene->bake_dir.clear();      // bake in memory: no cache to load instead of training
  clear_training_state_memo();  // a kept training would report nothing
  std::vector<std::pair<std::string, double>> heard;
  CreateOptions options;
  options.bake_progress = [&](const std::string&, const std::string& stage, double f) {
    if (stage.rfind("cubature", 0) == 0) heard.emplace_back(stage, f);
  };
  Warnings w;
  auto world = World::create(scene.value(), w, options);
  ASSERT_TRUE(world.ok()) << world.error().to_string();
  int training = 0;
  for (std::size_t i = 0; i < heard.size(); ++i) {
    if (i > 0) EXPECT_GE(heard[i].second, heard[i - 1].second) << heard[i].first;
    if (heard[i].first.find("training poses") != std::string::npos && heard[i].second > 0.0) ++training;
  }
  EXPECT_EQ(training, 5);  // one report per pose
  ASSERT_FALSE(heard.empty());
  EXPECT_DOUBLE_EQ(heard.back().second, 1.0);
}

}  // namespace
}  // namespace quilt
