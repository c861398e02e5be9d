// `quilt capture`: frames at the capture rate, stale frames removed, MP4 through ffmpeg, exit
// codes. Skipped where the program reports no headless GL (exit code 5).
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

using test::binary_dir;
const auto& quote = test::shell_quote;

struct CaptureRun {
  int code = -1;
  std::string err;
};

CaptureRun run_quilt(const std::string& args, const std::string& dir, const std::string& env = "") {
  const test::ProcResult r = test::run_program(binary_dir() + "/quilt", args + " >/dev/null", dir, env);
  return {r.code, r.err};
}

// 4 × 1 × 1 cells: 20 vertices, 24 tets; dt = 0.01 s.
const char* kTinyBeam =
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
    "box = [[-0.001, -1.0, -1.0], [0.001, 1.0, 1.0]]\n";

class Capture : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_FALSE(binary_dir().empty()) << "QUILT_BINARY_DIR is not set";
    ASSERT_TRUE(fs::exists(binary_dir() + "/quilt")) << binary_dir() << "/quilt not built";
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = test::scratch_dir(std::string("capture/") + info->name());
    scene_ = (fs::path(dir_) / "scene.toml").string();
    std::ofstream(scene_) << kTinyBeam;
    out_ = (fs::path(dir_) / "frames").string();
    fs::remove_all(out_);
  }
  int png_count() const {
    int n = 0;
    for (const auto& e : fs::directory_iterator(out_))
      if (e.path().extension() == ".png") ++n;
    return n;
  }
  std::string dir_, scene_, out_;
};

TEST_F(Capture, WritesOneFramePerCaptureInterval) {
  // fps 50 at dt 0.01: a frame every 2 steps, so steps 0, 2, 4.
  fs::create_directories(out_);
  std::ofstream(fs::path(out_) / "frame_00009.png") << "stale";
  const CaptureRun r = run_quilt("capture " + quote(scene_) + " --out " + quote(out_) +
                              " --steps 4 --fps 50 --width 96 --height 64 -q", dir_);
  if (r.code == 5) GTEST_SKIP() << "no headless GL: " << r.err;
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(png_count(), 3);
  for (int i = 0; i < 3; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "frame_%05d.png", i);
    const fs::path p = fs::path(out_) / name;
    ASSERT_TRUE(fs::exists(p)) << p;
    EXPECT_GT(fs::file_size(p), 100u);
  }
  EXPECT_FALSE(fs::exists(fs::path(out_) / "frame_00009.png")) << "stale frame kept";
}

TEST_F(Capture, EncodesMp4WithFfmpeg) {
  if (std::system("command -v ffmpeg >/dev/null 2>&1") != 0) GTEST_SKIP() << "ffmpeg not installed";
  const std::string mp4 = (fs::path(dir_) / "out.mp4").string();
  fs::remove(mp4);
  const CaptureRun r = run_quilt("capture " + quote(scene_) + " --out " + quote(out_) + " --mp4 " + quote(mp4) +
                              " --steps 4 --fps 100 --width 96 --height 64 -q", dir_);
  if (r.code == 5) GTEST_SKIP() << "no headless GL: " << r.err;
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(png_count(), 5);
  ASSERT_TRUE(fs::exists(mp4));
  EXPECT_GT(fs::file_size(mp4), 0u);
  EXPECT_FALSE(fs::exists(mp4 + ".tmp"));
}

TEST_F(Capture, BadOptionsExit2) {
  EXPECT_EQ(run_quilt("capture " + quote(scene_) + " --out " + quote(out_) + " --fps 0", dir_).code, 2);
  EXPECT_EQ(run_quilt("capture " + quote(scene_) + " --out " + quote(out_) + " --width 0", dir_).code, 2);
  EXPECT_EQ(run_quilt("capture " + quote(dir_ + "/missing.toml") + " --out " + quote(out_), dir_).code, 2);
}

TEST_F(Capture, NoEglExits5WithAMessage) {
  // GLVND with no vendor library: EGL finds no display. Must be an error, never a crash.
  const CaptureRun r = run_quilt("capture " + quote(scene_) + " --out " + quote(out_) + " --steps 1 -q", dir_,
                          "__EGL_VENDOR_LIBRARY_FILENAMES=/nonexistent/egl_vendor.json");
  EXPECT_EQ(r.code, 5) << r.err;
  EXPECT_NE(r.err.find("EGL"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace quilt
