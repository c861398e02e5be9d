// `quilt run --record`, `quilt replay` and `quilt capture FILE.qrp`: re-simulating a scene with
// the same settings and thread count writes a bit-identical replay (the determinism test); the
// replay's probe trace equals the simulated one exactly; a changed scene or corrupted replay is
// refused with a message.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>

#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;
using test::binary_dir;
const auto& quote = test::shell_quote;

// A full-space body and a two-domain body in one scene, both moving (gravity, one pinned end),
// and a Bullet sphere that hits the two-domain body.
const char* kScene = R"(
[simulation]
dt = 0.01
steps = 25

[[body]]
name = "ref"
mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }
[body.material]
youngs_modulus = 2e5
[[body.pins]]
box = [[-0.001, -1, -1], [0.001, 1, 1]]
[[body.probes]]
name = "tip"
point = [0.4, 0.05, 0.05]

[[body]]
name = "split"
mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1], origin = [0, 0.5, 0] }
modes = 5
[body.material]
youngs_modulus = 2e5
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[body.initial]
angular_velocity = [0, 0, 1]
[[body.probes]]
name = "tip"
point = [0.4, 0.55, 0.05]

[[rigid]]
name = "ball"
shape = "sphere"
radius = 0.04
position = [0.3, 0.55, 0.2]
mass = 0.5
velocity = [0, 0, -2]
)";

class Replay : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(fs::exists(binary_dir() + "/quilt")) << binary_dir() << "/quilt not built";
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = test::scratch_dir(std::string("replay/") + info->name());
    scene_ = (fs::path(dir_) / "scene.toml").string();
    std::ofstream(scene_) << kScene;
  }
  test::ProcResult quilt(const std::string& args) {
    return test::run_program(binary_dir() + "/quilt", args, dir_, "OMP_NUM_THREADS=2");
  }
  std::string path(const std::string& name) const { return (fs::path(dir_) / name).string(); }
  std::string dir_, scene_;
};

TEST_F(Replay, SameSceneSameThreadsGivesBitIdenticalReplays) {
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --record " + quote(path("a.qrp"))).code, 0);
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --record " + quote(path("b.qrp"))).code, 0);
  const std::string a = test::read_file(path("a.qrp")), b = test::read_file(path("b.qrp"));
  ASSERT_GT(a.size(), 1000u);
  EXPECT_TRUE(a == b) << "two runs of the same scene differ";
  // And the replay really moved: a different setting gives different bytes.
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --set simulation.gravity=[0,0,-5] --record " + quote(path("c.qrp"))).code, 0);
  EXPECT_FALSE(a == test::read_file(path("c.qrp")));
}

// Every parallel sum is split and reduced in a fixed order, so the thread count does not
// change a result: the frames (all but the header's thread count and the checksum) are equal.
TEST_F(Replay, OneAndTwoThreadsGiveBitIdenticalFrames) {
  ASSERT_EQ(test::run_program(binary_dir() + "/quilt", "run " + quote(scene_) + " -q --record " + quote(path("one.qrp")),
                              dir_, "OMP_NUM_THREADS=1").code, 0);
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --record " + quote(path("two.qrp"))).code, 0);
  const std::string a = test::read_file(path("one.qrp")), b = test::read_file(path("two.qrp"));
  ASSERT_EQ(a.size(), b.size());
  ASSERT_GT(a.size(), 1000u);
  std::size_t differing = 0, first = a.size();
  for (std::size_t i = 0; i < a.size() - 8; ++i)
    if (a[i] != b[i]) ++differing, first = std::min(first, i);
  EXPECT_EQ(differing, 1u) << "first difference at byte " << first;  // the thread count, 1 vs 2
}

TEST_F(Replay, ReplayTraceEqualsTheSimulatedTrace) {
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --trace " + quote(path("sim.csv")) + " --record " + quote(path("a.qrp"))).code, 0);
  const test::ProcResult r = quilt("replay " + quote(path("a.qrp")) + " --info --trace " + quote(path("replay.csv")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("26 frames"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("body split: 2 domains, 10 modes"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("rigid bodies: 1"), std::string::npos) << r.out;
  const std::string sim = test::read_file(path("sim.csv"));
  ASSERT_GT(sim.size(), 100u);
  EXPECT_EQ(sim, test::read_file(path("replay.csv")));
}

TEST_F(Replay, ChangedSceneIsRefused) {
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --steps 3 --record " + quote(path("a.qrp"))).code, 0);
  std::ofstream(scene_, std::ios::app) << "\n# edited\n";
  const test::ProcResult r = quilt("replay " + quote(path("a.qrp")) + " --trace " + quote(path("t.csv")));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("scene file changed since the replay was recorded"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(path("t.csv")));
}

TEST_F(Replay, CorruptedReplayIsRefused) {
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --steps 3 --record " + quote(path("a.qrp"))).code, 0);
  std::string bytes = test::read_file(path("a.qrp"));
  bytes[bytes.size() / 2] = static_cast<char>(bytes[bytes.size() / 2] ^ 1);
  std::ofstream(path("a.qrp"), std::ios::binary) << bytes;
  const test::ProcResult r = quilt("replay " + quote(path("a.qrp")) + " --trace " + quote(path("t.csv")));
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("checksum mismatch"), std::string::npos) << r.err;
}

TEST_F(Replay, CaptureRendersAReplay) {
  ASSERT_EQ(quilt("run " + quote(scene_) + " -q --steps 6 --record " + quote(path("a.qrp"))).code, 0);
  const test::ProcResult r = quilt("capture " + quote(path("a.qrp")) + " --out " + quote(path("frames")) +
                                   " --fps 50 --width 64 --height 48 --domains -q");
  if (r.code == 5) GTEST_SKIP() << "no headless GL: " << r.err;
  ASSERT_EQ(r.code, 0) << r.err;
  int pngs = 0;
  for (const auto& e : fs::directory_iterator(path("frames"))) pngs += e.path().extension() == ".png";
  EXPECT_EQ(pngs, 4);  // steps 0, 2, 4, 6
  EXPECT_EQ(quilt("capture " + quote(path("a.qrp")) + " --out " + quote(path("f2")) + " --set simulation.dt=1").code, 2);
}

// A clamped bar in two domains with a full-space layer, cut through it at t = 0.1 s by a scene
// event: the replay records the cut and reproduces the run bit for bit; --cut is the same cut.
const char* kCutScene = R"(
[simulation]
dt = 0.01
steps = 25

[[body]]
name = "bar"
mesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2] }
method = "multidomain"
modes = 6
[body.material]
youngs_modulus = 2e5
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[[body.full_space]]
box = [[0.149, -1, -1], [0.251, 1, 1]]
[[body.pins]]
box = [[-0.001, -1, -1], [0.001, 1, 1]]
[[body.probes]]
name = "tip"
point = [0.4, 0.05, 0.05]
)";

TEST_F(Replay, CutRunReplaysBitForBitAndCaptureDrawsIt) {
  std::ofstream(path("cut.toml")) << kCutScene << "[[events]]\ntime = 0.1\naction = \"cut\"\nbody = \"bar\"\n"
                                              << "point = [0.2, 0.05, 0.04]\nnormal = [1, 0, 0]\n";
  std::ofstream(path("nocut.toml")) << kCutScene;
  const test::ProcResult run = quilt("run " + quote(path("cut.toml")) + " -q --trace " + quote(path("sim.csv")) + " --record " +
                                     quote(path("a.qrp")));
  ASSERT_EQ(run.code, 0) << run.err;
  const test::ProcResult r = quilt("replay " + quote(path("a.qrp")) + " --info --trace " + quote(path("replay.csv")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("cut before frame 11 (t = 0.11 s): body bar"), std::string::npos) << r.out;
  const std::string sim = test::read_file(path("sim.csv"));
  ASSERT_GT(sim.size(), 100u);
  EXPECT_EQ(sim, test::read_file(path("replay.csv")));
  // The same cut from the command line gives the same run; without it the tip does not fall.
  ASSERT_EQ(quilt("run " + quote(path("nocut.toml")) + " -q --cut 0.1:bar:0.2,0.05,0.04:1,0,0 --trace " + quote(path("cli.csv"))).code, 0);
  EXPECT_EQ(sim, test::read_file(path("cli.csv")));
  ASSERT_EQ(quilt("run " + quote(path("nocut.toml")) + " -q --trace " + quote(path("none.csv"))).code, 0);
  EXPECT_NE(sim, test::read_file(path("none.csv")));
  const test::ProcResult bad = quilt("run " + quote(path("nocut.toml")) + " -q --cut 0.1:beam:0.2,0.05,0.04:1,0,0");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("no body named \"beam\""), std::string::npos) << bad.err;

  // Capture from the scene and from the replay: the same pictures, before and after the cut.
  const std::string opts = " --fps 20 --width 64 --height 48 --domains -q";
  const test::ProcResult c1 = quilt("capture " + quote(path("cut.toml")) + " --out " + quote(path("f_run")) + opts);
  if (c1.code == 5) GTEST_SKIP() << "no headless GL: " << c1.err;
  ASSERT_EQ(c1.code, 0) << c1.err;
  ASSERT_EQ(quilt("capture " + quote(path("a.qrp")) + " --out " + quote(path("f_replay")) + opts).code, 0);
  ASSERT_EQ(quilt("capture " + quote(path("nocut.toml")) + " --out " + quote(path("f_none")) + opts).code, 0);
  for (const char* frame : {"frame_00000.png", "frame_00004.png"})
    EXPECT_EQ(test::read_file(path(std::string("f_run/") + frame)), test::read_file(path(std::string("f_replay/") + frame))) << frame;
  EXPECT_NE(test::read_file(path("f_run/frame_00004.png")), test::read_file(path("f_none/frame_00004.png")));
}

// A bar with three detail levels switched by scene events: the replay carries each frame's
// level, so `quilt replay` reproduces the run's trace exactly across the switches.
const char* kLevelScene = R"(
[simulation]
dt = 0.01
steps = 30

[[body]]
name = "bar"
mesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2] }
method = "multidomain"
[body.material]
youngs_modulus = 2e5
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[body.budget]
levels = [0.003, 0.01, 0.03]
max_modes = 8
reference_steps = 20
single_domain = false
level_energy_share = 1.0
[[body.pins]]
box = [[-0.001, -1, -1], [0.001, 1, 1]]
[[body.probes]]
name = "tip"
point = [0.4, 0.05, 0.05]

[[events]]
time = 0.05
action = "level"
body = "bar"
level = 2
[[events]]
time = 0.15
action = "level"
body = "bar"
level = 0
)";

TEST_F(Replay, LevelChangesReplayExactly) {
  std::ofstream(path("levels.toml")) << kLevelScene;
  const test::ProcResult bake = quilt("bake " + quote(path("levels.toml")));
  ASSERT_EQ(bake.code, 0) << bake.err;
  EXPECT_NE(bake.out.find("level 2, budget 0.03"), std::string::npos) << bake.out;
  const test::ProcResult run = quilt("run " + quote(path("levels.toml")) + " -q --trace " + quote(path("sim.csv")) + " --record " +
                                     quote(path("l.qrp")));
  ASSERT_EQ(run.code, 0) << run.err;
  const test::ProcResult r = quilt("replay " + quote(path("l.qrp")) + " --info --trace " + quote(path("replay.csv")));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("detail level 2: modes ["), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("level 2 from frame "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("level 0 from frame "), std::string::npos) << r.out;
  const std::string sim = test::read_file(path("sim.csv"));
  ASSERT_GT(sim.size(), 100u);
  EXPECT_EQ(sim, test::read_file(path("replay.csv")));
  // The switches change the run (level 2 sags otherwise than level 0).
  std::string still = kLevelScene;
  still.resize(still.find("[[events]]"));
  std::ofstream(path("still.toml")) << still;
  ASSERT_EQ(quilt("run " + quote(path("still.toml")) + " -q --trace " + quote(path("still.csv"))).code, 0);
  EXPECT_NE(sim, test::read_file(path("still.csv")));

  // The distance policy from the scene's camera: 5 m away, past level_distances = [0.5, 1], the
  // bar runs at its coarsest level; 0.3 m away, at its finest.
  for (const auto& [eye, level] : {std::pair<const char*, const char*>{"[0.2, -5, 0.05]", "level 2"}, {"[0.2, -0.3, 0.05]", "level 0"}}) {
    std::string far = still;
    far.replace(far.find("level_energy_share"), 0, "level_distances = [0.5, 1.0]\n");
    far += std::string("[camera]\nposition = ") + eye + "\ntarget = [0.2, 0.05, 0.05]\n";
    std::ofstream(path("far.toml")) << far;
    const test::ProcResult f = quilt("run " + quote(path("far.toml")) + " -q");
    ASSERT_EQ(f.code, 0) << f.err;
    EXPECT_NE(f.err.find(std::string("at the end bar at ") + level), std::string::npos) << eye << ": " << f.err;
  }
}

}  // namespace
}  // namespace quilt
