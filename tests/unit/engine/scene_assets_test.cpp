// The committed scenes: every file under assets/scenes parses; those whose meshes ship with
// quilt also build and take a few steps without failing. Scenes that read ../shared skip with
// a message when it is absent (a plain clone); their large meshes are only parsed here.
#include <gtest/gtest.h>

#include <filesystem>
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

std::vector<fs::path> committed_scenes() {
  std::vector<fs::path> out;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(QUILT_SOURCE_DIR) / "assets/scenes"))
    if (e.path().extension() == ".toml") out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

bool reads_shared(const fs::path& scene) {
  std::ifstream f(scene);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str().find("shared/data/meshes") != std::string::npos;
}

TEST(SceneAssets, EveryCommittedSceneParses) {
  int parsed = 0, skipped = 0;
  for (const fs::path& p : committed_scenes()) {
    auto s = load_scene(p.string());
    if (!s.ok() && reads_shared(p) && s.error().message.find("not found") != std::string::npos) {
      ++skipped;
      std::printf("skipped (no ../shared): %s\n", p.filename().c_str());
      continue;
    }
    EXPECT_TRUE(s.ok()) << p << ": " << (s.ok() ? "" : s.error().to_string());
    ++parsed;
  }
  EXPECT_GE(parsed + skipped, 9);
  EXPECT_GE(parsed, 6);  // the scenes with shipped or generated meshes
}

TEST(SceneAssets, ShippedScenesBuildAndStep) {
  const std::set<std::string> scenes = {"cantilever.toml", "beam_two_domains.toml", "beam.toml", "hammock.toml",
                                        "drop.toml", "box_on_hammock.toml", "beam_full_space.toml"};
  int built = 0;
  for (const fs::path& p : committed_scenes()) {
    if (!scenes.count(p.filename().string()) || reads_shared(p)) continue;
    Warnings warnings;
    auto w = World::load(p.string(), {}, warnings);
    ASSERT_TRUE(w.ok()) << p << ": " << w.error().to_string();
    for (int s = 0; s < 3; ++s) {
      const StepStatus st = (*w)->step();
      ASSERT_TRUE(st.ok()) << p << " step " << s << ": " << st.message;
    }
    ++built;
  }
  EXPECT_EQ(built, static_cast<int>(scenes.size()));
}

}  // namespace
}  // namespace quilt
