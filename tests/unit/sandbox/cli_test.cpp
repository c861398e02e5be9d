// Tests for the `quilt` program (sandbox/): runs the built binary on small scenes written to
// scratch directories and checks exit codes, stdout, stderr and the files it writes.
#include <gtest/gtest.h>

#include <algorithm>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

using test::binary_dir;
using test::ProcResult;
using test::read_file;
const auto& quote = test::shell_quote;

std::string scratch() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string dir = test::scratch_dir(std::string("cli/") + info->name());
  return dir;
}

std::string write_scene(const std::string& dir, const std::string& text) {
  const std::string path = (fs::path(dir) / "scene.toml").string();
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

/// Runs `program args` (args already quoted as needed), capturing stdout and stderr.
ProcResult run_program(const std::string& program, const std::string& args) {
  return test::run_program(program, args, scratch());
}

ProcResult run_quilt(const std::string& args) { return run_program(binary_dir() + "/quilt", args); }

/// A small clamped beam (5 × 2 × 2 vertices) with two probes.
const char* kBeam =
    "[simulation]\n"
    "dt = 0.01\n"
    "steps = 50\n"
    "gravity = [0.0, 0.0, -9.81]\n"
    "\n"
    "[[body]]\n"
    "name = \"beam\"\n"
    "mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }\n"
    "\n"
    "[body.material]\n"
    "model = \"neohookean\"\n"
    "youngs_modulus = 1e6\n"
    "poisson_ratio = 0.3\n"
    "density = 1000.0\n"
    "\n"
    "[[body.pins]]\n"
    "box = [[-0.001, -1.0, -1.0], [0.001, 1.0, 1.0]]\n"
    "\n"
    "[[body.probes]]\n"
    "name = \"tip\"\n"
    "point = [0.4, 0.1, 0.1]\n"
    "\n"
    "[[body.probes]]\n"
    "name = \"mid\"\n"
    "point = [0.2, 0.0, 0.0]\n";

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_FALSE(binary_dir().empty()) << "QUILT_BINARY_DIR is not set";
    ASSERT_TRUE(fs::exists(binary_dir() + "/quilt")) << binary_dir() << "/quilt not built";
  }
};

TEST_F(Cli, RunWritesTrace) {
  const std::string dir = scratch();
  const std::string scene = write_scene(dir, kBeam);
  const std::string trace = (fs::path(dir) / "t.csv").string();
  fs::remove(trace);
  const ProcResult r = run_quilt("run " + quote(scene) + " --steps 3 --trace " + quote(trace) + " -q");
  ASSERT_EQ(r.code, 0) << r.err;
  ASSERT_TRUE(fs::exists(trace));
  const auto rows = lines(read_file(trace));
  ASSERT_FALSE(rows.empty());
  EXPECT_EQ(rows[0], "step,time,probe,x,y,z");
  ASSERT_EQ(rows.size(), 1u + 4 * 2) << read_file(trace);  // steps 0..3, two probes
  int tip_rows = 0, mid_rows = 0;
  for (std::size_t i = 1; i < rows.size(); ++i) {
    std::vector<std::string> f;
    std::stringstream ss(rows[i]);
    for (std::string c; std::getline(ss, c, ',');) f.push_back(c);
    ASSERT_EQ(f.size(), 6u) << rows[i];
    const int step = std::stoi(f[0]);
    EXPECT_EQ(step, static_cast<int>((i - 1) / 2)) << rows[i];
    EXPECT_NEAR(std::stod(f[1]), 0.01 * step, 1e-12) << rows[i];
    if (f[2] == "tip") ++tip_rows;
    else if (f[2] == "mid") ++mid_rows;
    else ADD_FAILURE() << "unexpected probe name in " << rows[i];
    for (int c = 3; c < 6; ++c) EXPECT_TRUE(std::isfinite(std::stod(f[c]))) << rows[i];
  }
  EXPECT_EQ(tip_rows, 4);
  EXPECT_EQ(mid_rows, 4);
  // Step 0 is the rest position of the tip vertex; gravity pulls it down afterwards.
  const auto first_tip = lines(read_file(trace))[1];
  EXPECT_EQ(first_tip.rfind("0,0,tip,0.4", 0), 0u) << first_tip;
  // -q: no progress on stderr; the final probe positions go to stdout.
  EXPECT_EQ(r.err.find("step 3/3"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("beam.tip: "), std::string::npos) << r.out;
}

TEST_F(Cli, RunProfilePrintsTimingTable) {
  const std::string scene = write_scene(scratch(), kBeam);
  const ProcResult r = run_quilt("run " + quote(scene) + " --steps 2 --profile -q");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("full_space_implicit"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("total"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("median ms"), std::string::npos) << r.out;
}

TEST_F(Cli, UnknownKeyExits2AndNamesKeyAndLine) {
  std::string text = kBeam;
  text.insert(text.find("steps = 50"), "dtt = 0.01\n");  // becomes line 3
  const std::string scene = write_scene(scratch(), text);
  const ProcResult r = run_quilt("run " + quote(scene) + " --steps 1 -q");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("scene.toml:3: 'simulation.dtt': unknown key"), std::string::npos) << r.err;
}

TEST_F(Cli, BadSetExits2) {
  const std::string scene = write_scene(scratch(), kBeam);
  const ProcResult r = run_quilt("run " + quote(scene) + " --steps 1 -q --set body.nosuch.x=1");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("no body named \"nosuch\""), std::string::npos) << r.err;
}

TEST_F(Cli, MissingSceneExits2) {
  const std::string missing = (fs::path(scratch()) / "no_such_scene.toml").string();
  fs::remove(missing);
  const ProcResult r = run_quilt("run " + quote(missing) + " -q");
  EXPECT_EQ(r.code, 2) << r.err;
  EXPECT_NE(r.err.find("no_such_scene.toml"), std::string::npos) << r.err;
}

TEST_F(Cli, ModalJson) {
  const std::string scene = write_scene(scratch(), kBeam);
  const ProcResult r = run_quilt("modal " + quote(scene) + " --count 3 --json");
  ASSERT_EQ(r.code, 0) << r.err;
  static const std::regex kJson(
      R"(^\{"frequencies_hz": \[([-+0-9.eE]+), ([-+0-9.eE]+), ([-+0-9.eE]+)\]\}\n$)");
  std::smatch m;
  ASSERT_TRUE(std::regex_match(r.out, m, kJson)) << r.out;
  const double f1 = std::stod(m[1]), f2 = std::stod(m[2]), f3 = std::stod(m[3]);
  EXPECT_GT(f1, 0.0) << r.out;
  EXPECT_LE(f1, f2) << r.out;
  EXPECT_LE(f2, f3) << r.out;
  EXPECT_TRUE(std::isfinite(f3)) << r.out;
}

TEST_F(Cli, StaticCantileverWithGravityOverride) {
  const std::string scene = QUILT_SOURCE_DIR "/assets/scenes/cantilever.toml";
  const std::string trace = (fs::path(scratch()) / "static.csv").string();
  fs::remove(trace);
  const ProcResult r = run_quilt("static " + quote(scene) + " --set 'simulation.gravity=[0,0,-0.0981]' --trace " +
                      quote(trace));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("beam.tip: "), std::string::npos) << r.out;
  const auto rows = lines(read_file(trace));
  ASSERT_EQ(rows.size(), 2u) << read_file(trace);
  EXPECT_EQ(rows[0], "step,time,probe,x,y,z");
  // A hundredth of g sags the tip a little, downwards.
  std::vector<std::string> f;
  std::stringstream ss(rows[1]);
  for (std::string c; std::getline(ss, c, ',');) f.push_back(c);
  ASSERT_EQ(f.size(), 6u) << rows[1];
  EXPECT_EQ(f[2], "tip");
  const double z = std::stod(f[5]);
  EXPECT_LT(z, 0.05) << rows[1];
  EXPECT_GT(z, 0.0) << rows[1];
}

TEST_F(Cli, MinimalExampleRuns) {
  const ProcResult r = run_program(binary_dir() + "/examples/minimal", "");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("frame 29"), std::string::npos) << r.out;
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// `quilt bake` on the committed two-domain beam: builds, then loads from the cache; the PLY
// export has one vertex per mesh vertex.
TEST(CliBench, SceneTableAndCubatureCurve) {
  const std::string dir = test::scratch_dir("cli/bench");
  const std::string scene = quote(QUILT_SOURCE_DIR "/assets/scenes/beam_two_domains.toml");
  const std::string set = "--set " + quote("simulation.bake_dir=\"" + dir + "/bakes\"") +
                          " --set body.beam.modes=8 --set body.beam.basis.linear_modes=6";
  ProcResult run = run_quilt("bench scene " + scene + " " + set + " --steps 3");
  ASSERT_EQ(run.code, 0) << run.err;
  EXPECT_NE(run.out.find("stage (Table 3)"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("domain dynamics"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("block Cholesky (domain order): 0 fill blocks"), std::string::npos) << run.out;
  EXPECT_NE(run.out.find("MFLOP/step"), std::string::npos) << run.out;  // the per-stage arithmetic table
  const std::string csv = dir + "/fig5.csv";
  std::filesystem::remove(csv);
  ProcResult cub = run_quilt("bench cubature " + scene + " " + set +
                             " --set body.beam.cubature.training_poses=6 --samples 4 8 --held-out 3 --csv " + quote(csv));
  ASSERT_EQ(cub.code, 0) << cub.err;
  const std::string table = read_file(csv);
  EXPECT_EQ(table.rfind("samples,domain_max", 0), 0u) << table;
  EXPECT_EQ(std::count(table.begin(), table.end(), '\n'), 3);
}

// `quilt bench bodies`: one row per count, each with both ways and what auto picks; `quilt
// bench scaling`: one row per mesh, with every stage's column, and its chart.
TEST(CliBench, BodiesAndScalingWriteTheirTables) {
  const std::string dir = test::scratch_dir("cli/bench_bodies");
  const std::string scene = quote(QUILT_SOURCE_DIR "/assets/scenes/beam_two_domains.toml");
  const std::string set = "--set " + quote("simulation.bake_dir=\"" + dir + "/bakes\"") +
                          " --set body.beam.modes=8 --set body.beam.basis.linear_modes=6";
  const std::string csv = dir + "/bodies.csv";
  std::filesystem::remove(csv);
  ProcResult bodies = run_quilt("bench bodies " + scene + " " + set + " --counts 1 2 --steps 2 --csv " + quote(csv));
  ASSERT_EQ(bodies.code, 0) << bodies.err;
  const std::string table = read_file(csv);
  EXPECT_EQ(table.rfind("bodies,threads,steps,ms_domains,ms_bodies,ms_auto,auto_choice\n1,", 0), 0u) << table;
  EXPECT_EQ(std::count(table.begin(), table.end(), '\n'), 3) << table;
  EXPECT_NE(table.find("\n2,"), std::string::npos) << table;

  const std::string out = dir + "/scaling";
  std::filesystem::remove_all(out);
  ProcResult scaling = run_quilt("bench scaling " + quote(QUILT_SOURCE_DIR "/assets/meshes/mat40x40/mat40x40.msh") +
                                 " --domains 3 --modes 8 --steps 2 --out " + quote(out));
  ASSERT_EQ(scaling.code, 0) << scaling.err;
  const std::string rows = read_file(out + "/scaling.csv");
  EXPECT_EQ(rows.rfind("mesh,vertices,tets,domains,modes,", 0), 0u) << rows;
  EXPECT_NE(rows.find("coupling_ms"), std::string::npos) << rows;
  EXPECT_EQ(std::count(rows.begin(), rows.end(), '\n'), 2) << rows;
  EXPECT_NE(rows.find(",3,8,"), std::string::npos) << rows;  // domains, modes
}

// quilt bench sleep: runs the block drop until the block sleeps and times both ways; a scene
// whose body never sleeps (sleeping off) is an error that names the keys.
TEST(CliBench, SleepTimesAnAsleepAndAnAwakeBody) {
  const std::string dir = test::scratch_dir("cli/bench_sleep");
  const std::string scene = quote(QUILT_SOURCE_DIR "/assets/scenes/contact/drop.toml");
  const std::string set = "--set " + quote("simulation.bake_dir=\"" + dir + "/bakes\"");
  const std::string csv = dir + "/sleep.csv";
  std::filesystem::remove(csv);
  ProcResult ok = run_quilt("bench sleep " + scene + " " + set + " --steps 3 --csv " + quote(csv));
  ASSERT_EQ(ok.code, 0) << ok.err;
  const std::string table = read_file(csv);
  EXPECT_EQ(table.rfind("scene,body,settle_steps,threads,steps,ms_awake,ms_asleep\n", 0), 0u) << table;
  EXPECT_NE(table.find(",block,"), std::string::npos) << table;
  EXPECT_EQ(std::count(table.begin(), table.end(), '\n'), 2) << table;
  ProcResult never = run_quilt("bench sleep " + scene + " " + set + " --set body.block.sleep.enabled=false --steps 3 --max-steps 50");
  EXPECT_NE(never.code, 0);
  EXPECT_NE(never.err.find("did not fall asleep in 50 steps"), std::string::npos) << never.err;
}

TEST(CliBake, BuildsThenLoadsFromCacheAndExportsPartition) {
  const std::string dir = test::scratch_dir("cli/bake");
  std::filesystem::remove_all(dir + "/bakes");
  const std::string scene = quote(QUILT_SOURCE_DIR "/assets/scenes/beam_two_domains.toml");
  const std::string set = "--set " + quote("simulation.bake_dir=\"" + dir + "/bakes\"") +
                          " --set body.beam.modes=8 --set body.beam.basis.linear_modes=6";
  ProcResult first = run_quilt("bake " + scene + " " + set + " --export-partition " + quote(dir + "/p.ply"));
  ASSERT_EQ(first.code, 0) << first.err;
  EXPECT_NE(first.out.find("2 domains"), std::string::npos) << first.out;
  EXPECT_NE(first.out.find("(built)"), std::string::npos) << first.out;
  EXPECT_NE(first.out.find("interface 0-1"), std::string::npos) << first.out;
  ProcResult second = run_quilt("bake " + scene + " " + set);
  ASSERT_EQ(second.code, 0) << second.err;
  EXPECT_NE(second.out.find("(from cache)"), std::string::npos) << second.out;
  const std::string ply = read_file(dir + "/p.ply");
  EXPECT_EQ(ply.rfind("ply\n", 0), 0u);
  EXPECT_NE(ply.find("element vertex 189\n"), std::string::npos);  // 21 × 3 × 3 box vertices
  ProcResult bad = run_quilt("bake " + scene + " --set body.beam.domains.method=voronoi");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("body.beam.domains.method"), std::string::npos) << bad.err;
}

// `quilt bake --budget E`: the choice, its prediction and the search's cost are printed; a
// second bake reads the choice back; a budget out of range is refused before anything is built.
TEST(CliBake, BudgetPrintsTheChoiceAndReadsItBack) {
  const std::string dir = test::scratch_dir("cli/bake_budget");
  std::filesystem::remove_all(dir + "/bakes");
  const std::string scene = quote(QUILT_SOURCE_DIR "/assets/scenes/beam_two_domains.toml");
  const std::string set = "--set " + quote("simulation.bake_dir=\"" + dir + "/bakes\"") +
                          " --set body.beam.basis.linear_modes=6 --set body.beam.budget.error=0.05 --set body.beam.budget.max_modes=10";
  ProcResult first = run_quilt("bake " + scene + " " + set + " --budget 0.01");
  ASSERT_EQ(first.code, 0) << first.err;
  EXPECT_NE(first.out.find("budget 0.01: modes ["), std::string::npos) << first.out;
  EXPECT_NE(first.out.find("predicted error"), std::string::npos) << first.out;
  EXPECT_NE(first.out.find("runs, reference "), std::string::npos) << first.out;
  ProcResult second = run_quilt("bake " + scene + " " + set + " --budget 0.01");
  ASSERT_EQ(second.code, 0) << second.err;
  EXPECT_NE(second.out.find("choice read from"), std::string::npos) << second.out;
  ProcResult bad = run_quilt("bake " + scene + " --budget 0.7");
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("--budget"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// The example checks itself (exit 1 on any failed check): the boxes' momentum goes into the
// block to 1e-6 of a box's, a box removed mid-contact, the kinematic paddle pushing the block.
TEST(CliExamples, GameLoopBuildsItsWorldInCodeAndExchangesMomentum) {
  const ProcResult r = run_program(binary_dir() + "/examples/game_loop", "150");
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("150 frames, 150 steps"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find(" 0 failures"), std::string::npos) << r.out;
}

// quilt in the example's own btDiscreteDynamicsWorld (the bit-identity with quilt owning the
// same scene is tests/unit/systems/world/bullet_attach_test.cpp): three boxes come to rest on
// the soft block (exit 3 otherwise).
TEST(CliExamples, BulletWorldExampleStacksBoxesOnTheBlock) {
  const ProcResult r = run_program(binary_dir() + "/examples/bullet_world", "180");
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("boxes on the block: yes"), std::string::npos) << r.out;
}

// Usage errors exit 2 (CLI11's own codes are 104-109), help 0.
TEST(CliUsage, ErrorsExitTwo) {
  EXPECT_EQ(run_quilt("").code, 2);
  EXPECT_EQ(run_quilt("frobnicate").code, 2);
  EXPECT_EQ(run_quilt("run").code, 2);
  EXPECT_EQ(run_quilt("modal " + quote(QUILT_SOURCE_DIR "/assets/scenes/cantilever.toml") + " --count 0").code, 2);
  EXPECT_EQ(run_quilt("run x.toml --no-such-flag").code, 2);
  EXPECT_EQ(run_quilt("--help").code, 0);
}

}  // namespace
}  // namespace quilt
