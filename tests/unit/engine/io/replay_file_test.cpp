// Replay files (engine/io/replay_file): a round trip keeps every double bit for bit; a
// truncated, corrupted, foreign or newer file is refused with a message naming it; a writer
// that is not closed leaves nothing under the real name.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/io/replay_file.hpp"
#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

ReplayHeader header() {
  ReplayHeader h;
  h.scene_path = "/somewhere/scene.toml";
  h.overrides = {"simulation.dt=0.02", "body.beam.modes=3"};
  h.scene_hash = 0x1234567890abcdefull;
  h.dt = 0.02;
  h.threads = 2;
  h.bodies = {{"ref", false, 5, {}}, {"beam", true, 0, {3, 2}}};
  h.rigid_count = 1;
  return h;
}

WorldState random_state(std::mt19937_64& rng, std::int64_t step) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  auto vec = [&](int n) {
    VecX v(n);
    for (int i = 0; i < n; ++i) v[i] = u(rng);
    return v;
  };
  WorldState s;
  s.step = step;
  s.time = 0.02 * static_cast<double>(step);
  s.bodies.resize(2);
  s.bodies[0].x = vec(15);
  s.bodies[0].v = vec(15);
  for (int r : {3, 2}) {
    DomainStateRecord d;
    d.c = vec(3);
    d.R = Eigen::Quaterniond(Eigen::Vector4d(vec(4)).normalized()).toRotationMatrix();
    d.v = vec(3);
    d.w = vec(3);
    d.w_local_prev = vec(3);
    d.q = vec(r);
    d.qd = vec(r);
    s.bodies[1].domains.push_back(d);
  }
  // Every other frame the domain body sleeps with the one rigid body in its island.
  for (auto& b : s.bodies) {
    b.quiet_time = 0.5 * (u(rng) + 1.0);
    b.sleep_lo = vec(3);
    b.sleep_hi = vec(3);
  }
  s.bodies[1].asleep = step % 2 == 1;
  if (s.bodies[1].asleep) s.bodies[1].island = {0};
  RigidStateRecord rg;
  rg.position = vec(3);
  rg.orientation = Eigen::Quaterniond(Eigen::Vector4d(vec(4)).normalized());
  rg.velocity = vec(3);
  rg.angular_velocity = vec(3);
  s.rigids.push_back(rg);
  return s;
}

bool bit_equal(const WorldState& a, const WorldState& b) {
  auto same = [](const auto& x, const auto& y) {
    if (x.size() != y.size()) return false;
    return x.size() == 0 || std::memcmp(x.data(), y.data(), sizeof(double) * static_cast<std::size_t>(x.size())) == 0;
  };
  if (a.step != b.step || a.time != b.time || a.bodies.size() != b.bodies.size() || a.rigids.size() != b.rigids.size())
    return false;
  for (std::size_t i = 0; i < a.bodies.size(); ++i) {
    if (!same(a.bodies[i].x, b.bodies[i].x) || !same(a.bodies[i].v, b.bodies[i].v)) return false;
    if (a.bodies[i].asleep != b.bodies[i].asleep || a.bodies[i].island != b.bodies[i].island ||
        std::memcmp(&a.bodies[i].quiet_time, &b.bodies[i].quiet_time, sizeof(double)) != 0 ||
        !same(a.bodies[i].sleep_lo, b.bodies[i].sleep_lo) || !same(a.bodies[i].sleep_hi, b.bodies[i].sleep_hi))
      return false;
    if (a.bodies[i].domains.size() != b.bodies[i].domains.size()) return false;
    for (std::size_t d = 0; d < a.bodies[i].domains.size(); ++d) {
      const auto &p = a.bodies[i].domains[d], &q = b.bodies[i].domains[d];
      if (!same(p.c, q.c) || !same(p.R, q.R) || !same(p.v, q.v) || !same(p.w, q.w) ||
          !same(p.w_local_prev, q.w_local_prev) || !same(p.q, q.q) || !same(p.qd, q.qd))
        return false;
    }
  }
  for (std::size_t i = 0; i < a.rigids.size(); ++i) {
    const auto &p = a.rigids[i], &q = b.rigids[i];
    if (!same(p.position, q.position) || !same(p.orientation.coeffs(), q.orientation.coeffs()) ||
        !same(p.velocity, q.velocity) || !same(p.angular_velocity, q.angular_velocity))
      return false;
  }
  return true;
}

std::string write_replay(const std::string& path, int frames, std::vector<WorldState>* written = nullptr) {
  std::mt19937_64 rng(7);
  auto w = ReplayWriter::open(path, header());
  EXPECT_TRUE(w.ok()) << (w.ok() ? "" : w.error().to_string());
  for (int i = 0; i < frames; ++i) {
    WorldState s = random_state(rng, i);
    EXPECT_TRUE(w->append(s).ok());
    if (written) written->push_back(s);
  }
  EXPECT_TRUE(w->close().ok());
  return path;
}

TEST(ReplayFile, RoundTripIsBitExact) {
  const std::string path = (fs::path(test::scratch_dir("replay_file")) / "a.qrp").string();
  std::vector<WorldState> written;
  write_replay(path, 25, &written);
  EXPECT_FALSE(fs::exists(temporary_path_for(path)));
  auto r = read_replay(path);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  const ReplayHeader h = header();
  EXPECT_EQ(r->header.scene_path, h.scene_path);
  EXPECT_EQ(r->header.overrides, h.overrides);
  EXPECT_EQ(r->header.scene_hash, h.scene_hash);
  EXPECT_EQ(r->header.dt, h.dt);
  EXPECT_EQ(r->header.threads, 2);
  ASSERT_EQ(r->header.bodies.size(), 2u);
  EXPECT_EQ(r->header.bodies[1].domain_modes, (std::vector<int>{3, 2}));
  ASSERT_EQ(r->frames.size(), written.size());
  for (std::size_t i = 0; i < written.size(); ++i) EXPECT_TRUE(bit_equal(r->frames[i], written[i])) << "frame " << i;
}

TEST(ReplayFile, EveryFlippedByteIsDetected) {
  const std::string dir = test::scratch_dir("replay_file/corrupt");
  const std::string path = write_replay((fs::path(dir) / "a.qrp").string(), 3);
  const std::string good = test::read_file(path);
  // Each byte position, flipped in turn (a stride keeps it quick), must make the file invalid.
  for (std::size_t i = 0; i < good.size(); i += 7) {
    std::string bad = good;
    bad[i] = static_cast<char>(bad[i] ^ 0x5a);
    const std::string p = (fs::path(dir) / "bad.qrp").string();
    std::ofstream(p, std::ios::binary) << bad;
    auto r = read_replay(p);
    ASSERT_FALSE(r.ok()) << "byte " << i << " flipped and still read";
    EXPECT_EQ(r.error().file, p);
    EXPECT_NE(r.error().message.find("not a valid quilt replay"), std::string::npos) << r.error().to_string();
  }
}

TEST(ReplayFile, TruncatedFileIsRefused) {
  const std::string dir = test::scratch_dir("replay_file/trunc");
  const std::string path = write_replay((fs::path(dir) / "a.qrp").string(), 4);
  const std::string good = test::read_file(path);
  for (std::size_t keep : {std::size_t{0}, std::size_t{5}, good.size() / 2, good.size() - 1}) {
    std::ofstream(path, std::ios::binary) << good.substr(0, keep);
    auto r = read_replay(path);
    EXPECT_FALSE(r.ok()) << keep << " bytes kept";
  }
}

TEST(ReplayFile, NewerVersionIsNamed) {
  const std::string dir = test::scratch_dir("replay_file/version");
  const std::string path = write_replay((fs::path(dir) / "a.qrp").string(), 1);
  std::string bytes = test::read_file(path);
  const std::uint32_t v = kReplayFormatVersion + 1;
  std::memcpy(bytes.data() + 4, &v, 4);
  std::ofstream(path, std::ios::binary) << bytes;
  auto r = read_replay(path);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("format version " + std::to_string(v)), std::string::npos) << r.error().to_string();
}

TEST(ReplayFile, MissingFileAndForeignFile) {
  const std::string dir = test::scratch_dir("replay_file/foreign");
  auto missing = read_replay((fs::path(dir) / "nosuch.qrp").string());
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.error().message.find("cannot open"), std::string::npos);
  const std::string p = (fs::path(dir) / "scene.qrp").string();
  std::ofstream(p) << "[simulation]\ndt = 0.01\n# not a replay, but long enough to have a footer\n";
  auto foreign = read_replay(p);
  ASSERT_FALSE(foreign.ok());
  EXPECT_NE(foreign.error().message.find("wrong magic"), std::string::npos) << foreign.error().to_string();
}

TEST(ReplayFile, FrameOfAnotherLayoutIsRefused) {
  const std::string path = (fs::path(test::scratch_dir("replay_file/layout")) / "a.qrp").string();
  auto w = ReplayWriter::open(path, header());
  ASSERT_TRUE(w.ok());
  std::mt19937_64 rng(1);
  WorldState s = random_state(rng, 0);
  s.bodies[1].domains[0].q.resize(4);
  auto st = w->append(s);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.error().message.find("mode count differs"), std::string::npos) << st.error().to_string();
}

TEST(ReplayFile, UnclosedWriterLeavesNoFile) {
  const std::string path = (fs::path(test::scratch_dir("replay_file/unclosed")) / "a.qrp").string();
  fs::remove(path);
  {
    auto w = ReplayWriter::open(path, header());
    ASSERT_TRUE(w.ok());
    std::mt19937_64 rng(1);
    ASSERT_TRUE(w->append(random_state(rng, 0)).ok());
    EXPECT_EQ(w->temporary_path(), temporary_path_for(path));
    EXPECT_TRUE(fs::exists(w->temporary_path()));
  }  // destroyed without close(), as when a run is interrupted
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(temporary_path_for(path)));
}

}  // namespace
}  // namespace quilt
