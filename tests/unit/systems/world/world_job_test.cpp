// Bakes a game does not wait for: a World built on a thread while the caller polls (WorldJob),
// and bakes shipped with the game read from memory (CreateOptions::bakes).
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "quilt/components/partition.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/quilt.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

SceneDesc beam_scene(const std::string& bake_dir, bool cubature) {
  std::vector<std::string> o = {"simulation.bake_dir=\"" + bake_dir + "\""};
  if (cubature) {
    o.push_back("body.beam.cubature.domain=\"optimized\"");
    o.push_back("body.beam.cubature.interface=\"uniform\"");
    o.push_back("body.beam.cubature.training_poses=6");
  }
  auto s = load_scene(QUILT_SOURCE_DIR "/assets/scenes/beam_two_domains.toml", o);
  EXPECT_TRUE(s.ok()) << (s.ok() ? "" : s.error().to_string());
  return s.value();
}

std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

fs::path scratch(const std::string& name) {
  const fs::path d = test::scratch_dir(name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

TEST(WorldJob, BuildsOnItsOwnThreadWhileTheCallerPolls) {
  const fs::path dir = scratch("world_job_poll");
  CreateOptions o;
  o.force_bake = true;
  auto job = WorldJob::start(beam_scene(dir.string(), false), o);
  std::vector<double> seen;
  int polls = 0;
  const auto t0 = std::chrono::steady_clock::now();
  while (!job->done()) {
    seen.push_back(job->progress());
    ++polls;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    ASSERT_LT(std::chrono::steady_clock::now() - t0, std::chrono::minutes(5));
  }
  EXPECT_GT(polls, 0) << "the caller kept running while the bake went on";
  for (std::size_t i = 1; i < seen.size(); ++i) EXPECT_LE(seen[i - 1], seen[i]);
  for (double p : seen) EXPECT_TRUE(p >= 0.0 && p <= 1.0);
  EXPECT_EQ(job->progress(), 1.0);
  auto world = job->take();
  ASSERT_TRUE(world.ok()) << world.error().to_string();
  EXPECT_FALSE(world.value()->step().failed());
  EXPECT_FALSE(job->take().ok());  // once
  const BakeFiles files = world.value()->bake_files(0);
  EXPECT_EQ(files.directory, dir.string());
  EXPECT_TRUE(fs::exists(dir / files.bases)) << files.bases;

  // A scene that cannot be built comes back as the job's error, not a crash.
  SceneDesc bad = beam_scene(dir.string(), false);
  bad.bodies[0].mesh.box_cells = {0, 1, 1};
  auto failing = WorldJob::start(bad);
  EXPECT_FALSE(failing->take().ok());
}

// A game that leaves the level while its body bakes cancels the job: it stops at the bake's
// next progress point with an error saying so, leaves no temporary or half-written bake file
// (a later build in the same folder succeeds on what is there), and a job destroyed while it
// runs stops the same way instead of finishing the bake first.
TEST(WorldJob, CancelStopsTheBuildAndLeavesTheBakeFolderUsable) {
  const fs::path dir = scratch("world_job_cancel");
  CreateOptions o;
  o.force_bake = true;
  auto job = WorldJob::start(beam_scene(dir.string(), true), o);
  const auto t0 = std::chrono::steady_clock::now();
  while (!job->done() && job->stage().empty()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    ASSERT_LT(std::chrono::steady_clock::now() - t0, std::chrono::minutes(5));
  }
  // The first progress report comes at the start of the bake, whose basis and cubature
  // training then take far longer than this loop's 1 ms poll: the cancel lands mid-bake.
  ASSERT_FALSE(job->done()) << "the bake finished before the first progress report was seen";
  job->cancel();
  EXPECT_TRUE(job->cancelled());
  auto world = job->take();
  ASSERT_FALSE(world.ok());
  EXPECT_NE(world.error().message.find("cancelled"), std::string::npos) << world.error().to_string();
  for (const auto& entry : fs::directory_iterator(dir))
    EXPECT_EQ(entry.path().filename().string().find(".tmp."), std::string::npos) << entry.path();
  auto again = WorldJob::start(beam_scene(dir.string(), true));
  auto rebuilt = again->take();
  ASSERT_TRUE(rebuilt.ok()) << rebuilt.error().to_string();
  EXPECT_FALSE(rebuilt.value()->step().failed());

  // Destroyed while running: the destructor cancels and joins.
  {
    auto dropped = WorldJob::start(beam_scene(scratch("world_job_dropped").string(), true), o);
    while (!dropped->done() && dropped->stage().empty()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

TEST(WorldJob, BakesReadFromMemoryEqualTheBakeFolderAndBadOnesAreRebuilt) {
  const fs::path dir = scratch("world_job_memory");
  Warnings w;
  auto on_disk = World::create(beam_scene(dir.string(), true), w).value();  // bakes into dir
  CreateOptions o;
  const BakeFiles files = on_disk->bake_files(0);
  ASSERT_FALSE(files.bases.empty());
  ASSERT_FALSE(files.cubature.empty());
  o.bakes[files.bases] = read_bytes(dir / files.bases);
  o.bakes[files.cubature] = read_bytes(dir / files.cubature);
  ASSERT_FALSE(o.bakes.begin()->second.empty());
  fs::remove_all(dir);  // the game ships the bytes, not the folder

  SceneDesc shipped = beam_scene("", true);
  Warnings w2;
  auto from_memory = World::create(shipped, w2, o);
  ASSERT_TRUE(from_memory.ok()) << from_memory.error().to_string();
  EXPECT_TRUE(w2.empty()) << w2.front();
  const auto& report = from_memory.value()->registry().get<BakeReport>(from_memory.value()->entity(0));
  EXPECT_TRUE(report.from_cache);
  EXPECT_FALSE(fs::exists(dir)) << "nothing written";
  for (int i = 0; i < 10; ++i) {
    ASSERT_FALSE(on_disk->step().failed());
    ASSERT_FALSE(from_memory.value()->step().failed());
  }
  EXPECT_EQ(on_disk->positions(0), from_memory.value()->positions(0));

  // Corrupt bytes: rebuilt, with a warning naming the file.
  EXPECT_EQ(from_memory.value()->bake_files(0).bases, files.bases);
  o.bakes[files.bases][40] ^= 0x5a;
  Warnings w3;
  auto rebuilt = World::create(shipped, w3, o);
  ASSERT_TRUE(rebuilt.ok());
  bool named = false;
  for (const auto& m : w3) named = named || m.find(files.bases) != std::string::npos;
  EXPECT_TRUE(named);
  EXPECT_FALSE(rebuilt.value()->registry().get<BakeReport>(rebuilt.value()->entity(0)).from_cache);
}

}  // namespace
}  // namespace quilt
