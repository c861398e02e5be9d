// What the libFuzzer targets in tests/fuzz/ (and reading the readers while writing them) found:
// one regression test per class. Each input is refused with an Error naming the file or line,
// or loads as it should; under the asan preset (UBSan without recovery) each also guards
// against the undefined behaviour that the fuzzers stopped on.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "quilt/engine/io/bake_cache.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/engine/io/replay_file.hpp"
#include "quilt/engine/util/hash.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

std::string scratch() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return test::scratch_dir(std::string("fuzz_findings/") + info->name());
}

std::string write(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string p = (fs::path(dir) / name).string();
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

// fuzz_bake_cache: a domain with no frequencies or no pool singular values (both optional)
// made the reader memcpy zero bytes to an empty Eigen vector's null data(), undefined
// behaviour. Such a bake loads, and so does one whose basis has no columns (a rigid domain,
// `modes = 0`: its U is 3n × 0 with null data); one with no rows is refused by name.
TEST(FuzzFindings, BakeWithEmptyArraysLoadsOrIsRefusedByName) {
  const std::string dir = scratch();
  BasisData b;
  b.U = MatX::Identity(6, 2);
  const std::string path = (fs::path(dir) / "empty.qbake").string();
  ASSERT_TRUE(save_bake_cache(path, 7, {b}).ok());
  auto loaded = load_bake_cache(path, 7);
  ASSERT_TRUE(loaded.ok()) << loaded.error().to_string();
  ASSERT_EQ(loaded->size(), 1u);
  EXPECT_EQ((*loaded)[0].frequencies_hz.size(), 0);
  EXPECT_EQ((*loaded)[0].pool_singular_values.size(), 0);

  BasisData rigid;
  rigid.U.resize(6, 0);
  ASSERT_TRUE(save_bake_cache(path, 7, {b, rigid}).ok());
  auto both = load_bake_cache(path, 7);
  ASSERT_TRUE(both.ok()) << both.error().to_string();
  ASSERT_EQ(both->size(), 2u);
  EXPECT_EQ((*both)[1].U.rows(), 6);
  EXPECT_EQ((*both)[1].U.cols(), 0);

  BasisData none;
  none.U.resize(0, 0);
  ASSERT_TRUE(save_bake_cache(path, 7, {b, none}).ok());
  auto refused = load_bake_cache(path, 7);
  ASSERT_FALSE(refused.ok());
  EXPECT_NE(refused.error().message.find("domain 1: basis is 0 x 0"), std::string::npos) << refused.error().to_string();
}

const std::string kScene =
    "[simulation]\ndt = 0.01\n[[body]]\nname = \"beam\"\nmesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }\n"
    "[body.material]\nyoungs_modulus = 1e6\n[[body.pins]]\nbox = [[-0.001, -1, -1], [0.001, 1, 1]]\n";

// fuzz_scene: toml11 3.7 reads out of bounds (ASan: heap-buffer-overflow in location::reset)
// when it reports invalid UTF-8 inside a literal string; in a basic string it throws as it
// should. Invalid UTF-8 is refused with its line before toml11 sees it; valid UTF-8 parses.
TEST(FuzzFindings, InvalidUtf8IsRefusedBeforeParsing) {
  for (const std::string bad : {"x = '\xff'\n", "x = '''a\n\xc0\xaf'''\n", "x = \"\xed\xa0\x80\"\n", "# \xf8\n"}) {
    auto s = parse_scene(kScene + bad, "/tmp/fuzz_findings/scene.toml");
    ASSERT_FALSE(s.ok()) << bad;
    EXPECT_EQ(s.error().line, bad.find("'''a\n") != std::string::npos ? 11 : 10) << s.error().to_string();
    EXPECT_NE(s.error().message.find("not valid UTF-8"), std::string::npos) << s.error().to_string();
  }
  auto set = parse_scene(kScene, "/tmp/fuzz_findings/scene.toml", {"body.beam.modes='\xe2\x82'"});
  ASSERT_FALSE(set.ok());
  EXPECT_EQ(set.error().file, "--set") << set.error().to_string();
  EXPECT_NE(set.error().message.find("not valid UTF-8"), std::string::npos) << set.error().to_string();

  auto ok = parse_scene(kScene + "[[body.probes]]\nname = 'tip \xc3\xa9\xe2\x82\xac\xf0\x9f\x98\x80'\npoint = [1, 0, 0]\n",
                        "/tmp/fuzz_findings/scene.toml");
  ASSERT_TRUE(ok.ok()) << ok.error().to_string();
  EXPECT_EQ(ok->bodies[0].probes[0].name, "tip \xc3\xa9\xe2\x82\xac\xf0\x9f\x98\x80");
}

// fuzz_scene: a [body.coupling] table without spring_stiffness took the default 0, failed the
// positivity check and built its error from the missing key's (null) value: undefined
// behaviour. The key is checked only when given; other keys in the table are refused by name,
// a non-positive one by its line, and method springs still asks for it.
TEST(FuzzFindings, CouplingTableWithoutSpringStiffness) {
  const std::string multi = kScene + "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.5]]\n";
  auto other = parse_scene(multi + "[body.coupling]\ndomain = \"optimized\"\n", "/tmp/fuzz_findings/scene.toml");
  ASSERT_FALSE(other.ok());
  EXPECT_EQ(other.error().key, "body.beam.coupling.domain") << other.error().to_string();
  auto empty = parse_scene(multi + "[body.coupling]\n", "/tmp/fuzz_findings/scene.toml");
  EXPECT_TRUE(empty.ok()) << empty.error().to_string();
  const std::string zero = multi + "[body.coupling]\nspring_stiffness = 0\n";
  auto z = parse_scene(zero, "/tmp/fuzz_findings/scene.toml");
  ASSERT_FALSE(z.ok());
  EXPECT_EQ(z.error().line, std::count(zero.begin(), zero.begin() + static_cast<long>(zero.find("spring_stiffness")), '\n') + 1)
      << z.error().to_string();
  EXPECT_NE(z.error().message.find("must be positive"), std::string::npos) << z.error().to_string();
  std::string with_springs = multi + "[body.coupling]\n";
  with_springs.replace(with_springs.find("name = \"beam\"\n"), 14, "name = \"beam\"\nmethod = \"springs\"\n");
  auto springs = parse_scene(with_springs, "/tmp/fuzz_findings/scene.toml");
  ASSERT_FALSE(springs.ok());
  EXPECT_NE(springs.error().message.find("needs"), std::string::npos) << springs.error().to_string();
}

// Found reading the Gmsh reader for fuzz_mesh_loaders: node tags at both ends of the 64-bit
// range overflowed the span of the tag map, and a 4.1 block count near 2^63 overflowed the
// running total it was checked with (signed overflow, undefined). The first mesh is valid and
// loads; the second is refused at the block's line.
TEST(FuzzFindings, GmshTagsAndCountsNearTheIntegerLimits) {
  const std::string dir = scratch();
  const std::string tags = write(dir, "tags.msh",
      "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n5\n-9223372036854775808 0 0 0\n2 1 0 0\n3 0 1 0\n4 0 0 1\n"
      "9223372036854775807 1 1 1\n$EndNodes\n$Elements\n1\n1 4 0 -9223372036854775808 2 3 4\n$EndElements\n");
  Warnings w;
  auto m = load_tet_mesh(tags, w);
  ASSERT_TRUE(m.ok()) << m.error().to_string();
  EXPECT_EQ(m->vertex_count(), 4);
  EXPECT_EQ(m->tet_count(), 1);

  const std::string count = write(dir, "count.msh",
      "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n2 5 1 5\n3 1 0 4\n1\n2\n3\n4\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
      "3 1 0 9223372036854775807\n$EndNodes\n");
  auto c = load_tet_mesh(count, w);
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.error().line, 15) << c.error().to_string();
  EXPECT_NE(c.error().message.find("node blocks hold more nodes than the 5"), std::string::npos) << c.error().to_string();
}

// fuzz_replay: a body with detail levels whose layout a cut's record changed to more domains
// than its levels list made the reader index a level's mode counts past their end. A cut of
// such a body, or levels that do not fit the frame's domains, is refused by name.
TEST(FuzzFindings, ReplayCutOfABodyWithDetailLevelsIsRefused) {
  const std::string dir = scratch();
  // One subspace body of one domain; after a cut (frame 1) it has two. Written without levels,
  // then the header's level count (offset 59: see hostile_input_test's offsets, plus one mode)
  // made two levels of one domain each.
  ReplayHeader h;
  h.scene_path = "s";
  h.dt = 0.01;
  h.threads = 1;
  h.bodies = {{"b", true, 0, {1}, {}}};
  const std::string path = (fs::path(dir) / "levels_cut.qrp").string();
  {
    auto w = ReplayWriter::open(path, h);
    ASSERT_TRUE(w.ok());
    for (int i = 0; i < 2; ++i) {
      WorldState s;
      s.step = i;
      s.time = 0.01 * i;
      s.bodies.resize(1);
      s.bodies[0].domains.resize(static_cast<std::size_t>(i + 1));
      for (auto& d : s.bodies[0].domains) d.q = d.qd = VecX::Zero(1);
      ASSERT_TRUE(w->append(s, i == 1 ? std::vector<ReplayCut>{ReplayCut{}} : std::vector<ReplayCut>{}).ok());
    }
    ASSERT_TRUE(w->close().ok());
  }
  std::string bytes;
  {
    std::ifstream in(path, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  ASSERT_TRUE(read_replay(path).ok());
  std::uint32_t zero = 1;
  std::memcpy(&zero, bytes.data() + 59, 4);
  ASSERT_EQ(zero, 0u) << "the header's layout moved: update the offset";
  const std::int32_t levels[3] = {2, 1, 0};  // two levels: [1], [0]
  bytes.replace(59, 4, reinterpret_cast<const char*>(levels), sizeof levels);
  const std::uint64_t sum = Hasher().bytes(bytes.data(), bytes.size() - 20).digest();
  std::memcpy(bytes.data() + bytes.size() - 8, &sum, 8);
  auto r = read_replay(write(dir, "forged.qrp", bytes));
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("detail levels"), std::string::npos) << r.error().to_string();
}

}  // namespace
}  // namespace quilt
