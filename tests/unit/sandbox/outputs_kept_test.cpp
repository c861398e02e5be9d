// Nothing is lost (issue 19): a run that fails leaves an earlier run's trace and replay as
// they were and writes its own good steps beside them; a device given as output is written,
// not replaced by a regular file; an interrupted run leaves no temporary file; every usage
// error exits 2.
#include <gtest/gtest.h>

#include <sys/stat.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;
const auto& quote = test::shell_quote;

// Soft and spun fast, the bar's energy check fails at step 1; at rest it runs.
const char* kScene = R"(
[simulation]
dt = 0.01
steps = 5
[solver]
max_energy_growth = 1e-9
[[body]]
name = "bar"
mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }
method = "multidomain"
modes = 4
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[body.initial]
angular_velocity = [0, 0, 200]
[body.material]
youngs_modulus = 1e3
[[body.probes]]
name = "tip"
point = [0.4, 0.05, 0.05]
)";

class OutputsKept : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = test::scratch_dir(std::string("outputs_kept/") + info->name());
    for (const auto& e : fs::directory_iterator(dir_)) fs::remove_all(e.path());
    scene_ = path("scene.toml");
    std::ofstream(scene_) << kScene;
  }
  test::ProcResult quilt(const std::string& args) {
    return test::run_program(test::binary_dir() + "/quilt", args, dir_, "OMP_NUM_THREADS=2");
  }
  std::string path(const std::string& name) const { return (fs::path(dir_) / name).string(); }
  bool temporaries_left() const {
    for (const auto& e : fs::directory_iterator(dir_))
      if (e.path().filename().string().find(".tmp") != std::string::npos) return true;
    return false;
  }
  std::string dir_, scene_;
};

TEST_F(OutputsKept, FailedRunLeavesEarlierOutputsAsTheyWere) {
  const std::string outputs = " --trace " + quote(path("t.csv")) + " --record " + quote(path("r.qrp"));
  const auto good = quilt("run " + quote(scene_) + " -q --set 'body.bar.initial.angular_velocity=[0,0,0]'" + outputs);
  ASSERT_EQ(good.code, 0) << good.err;
  const std::string trace = test::read_file(path("t.csv")), replay = test::read_file(path("r.qrp"));
  ASSERT_FALSE(trace.empty());
  ASSERT_FALSE(replay.empty());

  const auto bad = quilt("run " + quote(scene_) + " -q" + outputs);
  ASSERT_EQ(bad.code, 3) << bad.err;
  EXPECT_EQ(test::read_file(path("t.csv")), trace);  // was replaced by the failed run's
  EXPECT_EQ(test::read_file(path("r.qrp")), replay);
  // The failed run's good steps (step 0 only) are beside them, and say so.
  EXPECT_NE(bad.err.find("t.failed.csv"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("r.failed.qrp"), std::string::npos) << bad.err;
  const std::string failed_trace = test::read_file(path("t.failed.csv"));
  EXPECT_NE(failed_trace.find("\n0,0,tip,"), std::string::npos) << failed_trace;
  EXPECT_EQ(failed_trace.find("\n1,"), std::string::npos) << failed_trace;
  const auto read_back = quilt("replay " + quote(path("r.failed.qrp")));
  EXPECT_EQ(read_back.code, 0) << read_back.err;
  EXPECT_FALSE(temporaries_left());
}

// As root, `--trace /dev/full` used to rename a regular file onto the device node.
TEST_F(OutputsKept, DeviceOutputIsWrittenInPlaceNeverReplaced) {
  struct stat before {};
  ASSERT_EQ(::stat("/dev/null", &before), 0);
  ASSERT_TRUE(S_ISCHR(before.st_mode));
  const auto r = quilt("run " + quote(scene_) + " -q --set 'body.bar.initial.angular_velocity=[0,0,0]' --trace /dev/null");
  EXPECT_EQ(r.code, 0) << r.err;
  struct stat after {};
  ASSERT_EQ(::stat("/dev/null", &after), 0);
  EXPECT_TRUE(S_ISCHR(after.st_mode));
  EXPECT_EQ(after.st_rdev, before.st_rdev);
  // A replay is a regular file: a device is refused before anything is simulated.
  const auto rec = quilt("run " + quote(scene_) + " -q --set 'body.bar.initial.angular_velocity=[0,0,0]' --record /dev/null");
  EXPECT_EQ(rec.code, 4) << rec.err;
  EXPECT_NE(rec.err.find("not a regular file"), std::string::npos) << rec.err;
  if (fs::exists("/dev/full")) {
    const auto full = quilt("run " + quote(scene_) + " -q --set 'body.bar.initial.angular_velocity=[0,0,0]' --trace /dev/full");
    EXPECT_EQ(full.code, 4) << full.err;
    struct stat st {};
    ASSERT_EQ(::stat("/dev/full", &st), 0);
    EXPECT_TRUE(S_ISCHR(st.st_mode));
  }
}

// SIGTERM while recording: the temporary replay beside the target is removed.
TEST_F(OutputsKept, InterruptedRunLeavesNoTemporaryFile) {
  const std::string script =
      test::binary_dir() + "/quilt run " + quote(scene_) +
      " -q --steps 100000000 --set 'body.bar.initial.angular_velocity=[0,0,0]' --record " + quote(path("r.qrp")) +
      " & pid=$!; for i in $(seq 300); do ls " + quote(dir_) + " | grep -q 'r.qrp.tmp' && break; sleep 0.05; done; "
      "ls " + quote(dir_) + " | grep -q 'r.qrp.tmp' && echo recording; kill -TERM $pid; wait $pid; echo status=$?";
  const auto r = test::run_program("/bin/sh", "-c " + quote(script), dir_);
  EXPECT_NE(r.out.find("recording"), std::string::npos) << r.out << r.err;  // it was writing
  EXPECT_NE(r.out.find("status=143"), std::string::npos) << r.out;          // killed by SIGTERM
  EXPECT_FALSE(temporaries_left());
  EXPECT_FALSE(fs::exists(path("r.qrp")));
}

TEST_F(OutputsKept, UsageErrorsExitTwo) {
  for (const std::string& args : std::vector<std::string>{"run " + quote(scene_) + " --steps -1", "run " + quote(scene_) + " --bogus",
                                 "bench full " + quote(scene_) + " --steps 0", "run", "nosuchcommand",
                                 "run " + quote(scene_) + " --set 'simulation.steps=1000000000000'"}) {
    const auto r = quilt(args);
    EXPECT_EQ(r.code, 2) << args << "\n" << r.err;
  }
}

}  // namespace
}  // namespace quilt
