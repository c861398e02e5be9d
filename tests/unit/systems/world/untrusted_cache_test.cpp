// Bake (.qbake) and cubature (.qcub) caches are untrusted input (issue 19): a file with a
// valid checksum but hostile counts, out-of-range element indices or degenerate content (a zero
// mode, NaN frequencies, all-zero weights) must be rebuilt with a warning that says why — never
// crash, never be refused, never change the result. The checksum is recomputed after each
// edit, as a hostile file would have it.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/util/hash.hpp"
#include "quilt/world.hpp"
#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

const char* kScene = R"(
[simulation]
dt = 0.01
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

class UntrustedCache : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = test::scratch_dir(std::string("untrusted_cache/") + info->name());
    fs::remove_all(fs::path(dir_) / "bakes");
    scene_ = (fs::path(dir_) / "scene.toml").string();
    std::ofstream(scene_) << kScene;
    auto s = load_scene(scene_);
    ASSERT_TRUE(s.ok()) << s.error().to_string();
    reference_ = run(nullptr);  // bakes both caches
    ASSERT_TRUE(fs::exists(qbake_) && fs::exists(qcub_));
  }

  /// The tip after 5 steps; `warnings` (when given) gets what loading said.
  Vec3 run(Warnings* warnings) {
    Warnings w;
    auto world = World::load(scene_, {}, w);
    EXPECT_TRUE(world.ok()) << world.error().to_string();
    if (!world.ok()) return Vec3::Constant(std::numeric_limits<double>::quiet_NaN());
    const BakeFiles files = (*world)->bake_files(0);
    qbake_ = (fs::path(files.directory) / files.bases).string();
    qcub_ = (fs::path(files.directory) / files.cubature).string();
    for (int s = 0; s < 5; ++s) EXPECT_FALSE((*world)->step().failed());
    if (warnings) *warnings = w;
    return (*world)->probe_samples().at(0).position;
  }

  /// Overwrites sizeof(T) bytes at `at` (or `count` copies) and recomputes the checksum.
  template <class T>
  void tamper(const std::string& path, std::size_t at, T value, std::size_t count = 1) {
    std::string b = test::read_file(path);
    ASSERT_LE(at + count * sizeof(T), b.size() - 8);
    for (std::size_t i = 0; i < count; ++i) std::memcpy(b.data() + at + i * sizeof(T), &value, sizeof(T));
    const std::uint64_t sum = Hasher().bytes(b.data(), b.size() - 8).digest();
    std::memcpy(b.data() + b.size() - 8, &sum, 8);
    std::ofstream(path, std::ios::binary | std::ios::trunc) << b;
  }

  /// Loads again after tampering: a warning containing `why` and "rebuilding"/"rebaking", the
  /// same result as the clean bake, and a cache that loads silently afterwards.
  void expect_rebuilt(const std::string& why) {
    Warnings w;
    const Vec3 tip = run(&w);
    std::string all;
    for (const auto& s : w) all += s + "\n";
    EXPECT_NE(all.find(why), std::string::npos) << all;
    EXPECT_TRUE(all.find("rebuilding") != std::string::npos || all.find("rebaking") != std::string::npos) << all;
    EXPECT_EQ(tip, reference_);
    Warnings again;
    run(&again);
    for (const auto& s : again) EXPECT_EQ(s.find("rebuild"), std::string::npos) << s;
  }

  std::string dir_, scene_, qbake_, qcub_;
  Vec3 reference_;
};

// .qbake: "QUILTBAK" u32 version u64 key | u32 domains @20 | u32 rows @24, u32 cols @28,
// U @32 (column-major), u32 nf, nf frequencies, ...
TEST_F(UntrustedCache, BakeWithAHostileDomainCountIsRebuilt) {
  tamper<std::uint32_t>(qbake_, 20, 0xffffffffu);  // was std::bad_alloc
  expect_rebuilt("domains");
}

TEST_F(UntrustedCache, BakeWithAHostileBasisSizeIsRebuilt) {
  tamper<std::uint32_t>(qbake_, 28, 0x7fffffffu);
  expect_rebuilt("truncated");
}

TEST_F(UntrustedCache, BakeWithAZeroModeIsRebuilt) {
  std::uint32_t rows = 0;
  std::memcpy(&rows, test::read_file(qbake_).data() + 24, 4);
  tamper<double>(qbake_, 32, 0.0, rows);  // the first mode of domain 0
  expect_rebuilt("mode 0 is zero");
}

TEST_F(UntrustedCache, BakeWithNanFrequenciesIsRebuilt) {
  const std::string b = test::read_file(qbake_);
  std::uint32_t rows = 0, cols = 0;
  std::memcpy(&rows, b.data() + 24, 4);
  std::memcpy(&cols, b.data() + 28, 4);
  tamper<double>(qbake_, 32 + 8 * std::size_t{rows} * cols + 4, std::numeric_limits<double>::quiet_NaN());
  expect_rebuilt("frequencies");
}

// .qcub: "QUILTCUB" u32 version u64 key f64 f64 | u32 domain rules @36 | rule 0: u32 n @40,
// n × i32 elements @44, n × f64 weights, ...
TEST_F(UntrustedCache, CubatureWithAnElementOutOfRangeIsRebaked) {
  tamper<std::int32_t>(qcub_, 44, 1 << 20);  // was a segfault
  expect_rebuilt("out of range");
}

TEST_F(UntrustedCache, CubatureWithAllZeroWeightsIsRebaked) {
  std::uint32_t n = 0;
  std::memcpy(&n, test::read_file(qcub_).data() + 40, 4);
  ASSERT_GT(n, 0u);
  tamper<double>(qcub_, 44 + 4 * std::size_t{n}, 0.0, n);
  expect_rebuilt("every weight is zero");
}

// After rule 0's weights: f64 training error, u32 sets (0), u32 rows (0), u32 m @60 + 12n, then
// the m × m linear correction (the default exact linear part).
TEST_F(UntrustedCache, CubatureWithANanLinearCorrectionIsRebaked) {
  std::uint32_t n = 0, m = 0;
  std::memcpy(&n, test::read_file(qcub_).data() + 40, 4);
  std::memcpy(&m, test::read_file(qcub_).data() + 60 + 12 * std::size_t{n}, 4);
  ASSERT_GT(m, 0u);
  tamper<double>(qcub_, 64 + 12 * std::size_t{n} + 8 * std::size_t{m}, std::numeric_limits<double>::quiet_NaN());
  expect_rebuilt("malformed");
}

TEST_F(UntrustedCache, CubatureWithAHostileRuleCountIsRebaked) {
  tamper<std::uint32_t>(qcub_, 36, 0xfffffff0u);  // was std::bad_alloc
  expect_rebuilt("malformed");
}

}  // namespace
}  // namespace quilt
