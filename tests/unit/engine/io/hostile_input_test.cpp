// Hostile and careless input to the readers (issue 19): one regression test per class of input
// that crashed quilt or was accepted as nonsense — unreferenced mesh vertices, TOML nested
// thousands deep or on one endless line, absurd sizes and integers, non-finite values, files
// whose checksum is valid but whose counts are hostile. Each must end in an Error naming the
// file, line or key, never in a crash, an allocation failure or a silently wrong scene.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>

#include "quilt/engine/io/mesh_check.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/engine/io/replay_file.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/util/hash.hpp"
#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/world.hpp"
#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

std::string scratch() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return test::scratch_dir(std::string("hostile/") + info->name());
}

std::string write(const std::string& dir, const std::string& name, const std::string& text) {
  const std::string p = (fs::path(dir) / name).string();
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

// A clamped 8-cell box as a TetGen mesh, with the .ele's tet count cut to `keep` (the rest of
// the lines are still there; the reader stops at the count), so vertices go unreferenced.
std::string short_ele_mesh(const std::string& dir, int keep) {
  const TetMesh m = make_box_tet_mesh(Vec3(0.4, 0.1, 0.1), 4, 1, 1);
  std::ofstream node(fs::path(dir) / "bar.node");
  node << m.vertex_count() << " 3 0 0\n";
  for (int i = 0; i < m.vertex_count(); ++i)
    node << i << ' ' << m.rest_positions(0, i) << ' ' << m.rest_positions(1, i) << ' ' << m.rest_positions(2, i) << '\n';
  std::ofstream ele(fs::path(dir) / "bar.ele");
  ele << keep << " 4 0\n";
  for (int e = 0; e < m.tet_count(); ++e)
    ele << e << ' ' << m.tets[e][0] << ' ' << m.tets[e][1] << ' ' << m.tets[e][2] << ' ' << m.tets[e][3] << '\n';
  return (fs::path(dir) / "bar.ele").string();
}

std::string scene_text(const std::string& mesh, const std::string& method, const std::string& extra = "") {
  return "[simulation]\ndt = 0.01\nsteps = 3\n[[body]]\nname = \"bar\"\nmesh = \"" + mesh + "\"\nmethod = \"" +
         method + "\"\n[body.material]\nyoungs_modulus = 1e5\n[[body.pins]]\nbox = [[-0.001, -1, -1], [0.001, 1, 1]]\n" +
         extra;
}

// Crash class 1: a .ele whose count leaves vertices unreferenced aborted the static and the
// dynamic full-space solves ("double free or corruption": a write before the matrix). They
// are dropped with a warning naming them; both solves then run.
TEST(HostileInput, ElementCountLeavingVerticesUnreferencedIsRepaired) {
  const std::string dir = scratch();
  const std::string mesh = short_ele_mesh(dir, 12);  // 12 of 24 tets: the far half unused
  Warnings w;
  auto m = load_tet_mesh(mesh, w);
  ASSERT_TRUE(m.ok()) << m.error().to_string();
  EXPECT_LT(m->vertex_count(), 20);
  ASSERT_FALSE(w.empty());
  EXPECT_NE(w[0].find("dropped"), std::string::npos) << w[0];
  EXPECT_EQ(m->source_vertex.size(), static_cast<size_t>(m->vertex_count()));
  for (const std::string method : {"full", "subspace"}) {
    const std::string scene = write(dir, "scene_" + method + ".toml", scene_text(mesh, method));
    Warnings ww;
    auto world = World::load(scene, {}, ww);
    ASSERT_TRUE(world.ok()) << world.error().to_string();
    for (int s = 0; s < 3; ++s) {
      const StepStatus st = (*world)->step();
      ASSERT_FALSE(st.failed()) << method << ": " << st.message;
    }
  }
  const auto r = test::run_program(test::binary_dir() + "/quilt", "static " + test::shell_quote(write(dir, "s.toml", scene_text(mesh, "full"))), dir);
  EXPECT_EQ(r.code, 0) << r.err;
}

// Three identical tets and nothing else: the rest of the vertices unreferenced, the duplicates
// kept with a warning; a mesh whose tets use no vertex at all is refused.
TEST(HostileInput, ThreeIdenticalTetsLoadAsOneBodyOfFourVertices) {
  const std::string dir = scratch();
  write(dir, "t.node", "6 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n4 5 5 5\n5 6 6 6\n");
  const std::string ele = write(dir, "t.ele", "3 4 0\n0 0 1 2 3\n1 0 1 2 3\n2 0 1 2 3\n");
  Warnings w;
  auto m = load_tet_mesh(ele, w);
  ASSERT_TRUE(m.ok()) << m.error().to_string();
  EXPECT_EQ(m->vertex_count(), 4);
  EXPECT_EQ(m->tet_count(), 3);
  TetMesh none;
  none.rest_positions = Mat3X::Zero(3, 4);
  Warnings w2;
  EXPECT_FALSE(check_and_repair_tet_mesh(none, w2).ok());
}

// A mesh a program built in memory is refused, not renumbered under it.
TEST(HostileInput, InMemoryMeshWithAStrayVertexIsRefused) {
  BodyDesc b;
  b.name = "m";
  TetMesh t = make_box_tet_mesh(Vec3(0.2, 0.1, 0.1), 2, 1, 1);
  t.rest_positions.conservativeResize(3, t.vertex_count() + 1);
  t.rest_positions.col(t.vertex_count() - 1) = Vec3(5, 5, 5);
  b.mesh.tets = std::make_shared<const TetMesh>(t);
  SceneDesc s;
  s.bodies.push_back(b);
  Warnings w;
  auto world = World::create(s, w);
  ASSERT_FALSE(world.ok());
  EXPECT_NE(world.error().message.find("used by no tet"), std::string::npos) << world.error().to_string();
}

TEST(HostileInput, TenNodeHeaderOnFourNodeLinesIsRefused) {
  const std::string dir = scratch();
  write(dir, "t.node", "4 3 0 0\n0 0 0 0\n1 1 0 0\n2 0 1 0\n3 0 0 1\n");
  const std::string ele = write(dir, "t.ele", "1 10 0\n0 0 1 2 3\n");
  Warnings w;
  auto m = load_tet_mesh(ele, w);
  ASSERT_FALSE(m.ok());
  EXPECT_EQ(m.error().line, 2) << m.error().to_string();
  EXPECT_NE(m.error().message.find("mid-edge"), std::string::npos) << m.error().to_string();
}

const std::string kScene =
    "[simulation]\ndt = 0.01\n[[body]]\nname = \"beam\"\nmesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }\n"
    "[body.material]\nyoungs_modulus = 1e6\n[[body.pins]]\nbox = [[-0.001, -1, -1], [0.001, 1, 1]]\n";

Error parse_error(const std::string& text, const std::vector<std::string>& sets = {}) {
  auto s = parse_scene(text, "/tmp/hostile/scene.toml", sets);
  EXPECT_FALSE(s.ok());
  return s.ok() ? Error{} : s.error();
}

// Crash class 2: a value nested 10,000 deep (or 50,000 nested inline tables, also through
// --set) overflowed toml11's recursive parser.
TEST(HostileInput, DeeplyNestedTomlIsRefusedBeforeParsing) {
  const Error a = parse_error(kScene + "x = " + std::string(10000, '[') + std::string(10000, ']') + "\n");
  EXPECT_EQ(a.line, 10) << a.to_string();
  EXPECT_NE(a.message.find("nested more than 64"), std::string::npos) << a.to_string();
  std::string inline_tables;
  for (int i = 0; i < 50000; ++i) inline_tables += "{a=";
  inline_tables += "1" + std::string(50000, '}');
  const Error b = parse_error(kScene, {"body.beam.modes=" + inline_tables});
  EXPECT_EQ(b.file, "--set") << b.to_string();
  // Brackets inside strings and comments are not nesting.
  auto ok = parse_scene(kScene + "# " + std::string(100, '[') + "\n[body.contact]\n", "/tmp/hostile/scene.toml");
  EXPECT_TRUE(ok.ok()) << ok.error().to_string();
  auto ok2 = parse_scene(kScene + "[[body.probes]]\nname = \"" + std::string(100, '{') + "\"\npoint = [1, 0, 0]\n",
                         "/tmp/hostile/scene.toml");
  EXPECT_TRUE(ok2.ok()) << ok2.error().to_string();
}

// toml11 copies a value's line per value: 50,000 values on one line took 27 s.
TEST(HostileInput, EndlessLineIsRefused) {
  std::string line = "x = [";
  for (int i = 0; i < 50000; ++i) line += "1,";
  const Error e = parse_error(kScene + line + "]\n");
  EXPECT_EQ(e.line, 10) << e.to_string();
  EXPECT_NE(e.message.find("longer than"), std::string::npos) << e.to_string();
}

// Crash class 3 and nonsense: cells = [2000]³ threw std::bad_alloc; a count of 2⁶³−1 wrapped
// and ran with different output each time.
TEST(HostileInput, AbsurdBoxCellsAreRefusedBeforeAllocating) {
  for (const std::string cells : {"[2000, 2000, 2000]", "[9223372036854775807, 1, 1]"}) {
    const Error e = parse_error(kScene, {"body.beam.mesh={box=[1.0,0.1,0.1],cells=" + cells + "}"});
    EXPECT_EQ(e.key, "body.beam.mesh.cells") << e.to_string();
    EXPECT_NE(e.message.find("LoadLimits::max_tets"), std::string::npos) << e.to_string();
  }
  // The same through the API, which does not parse.
  SceneDesc s;
  BodyDesc b;
  b.name = "box";
  b.mesh.generated_box = true;
  b.mesh.box_cells = {2000, 2000, 2000};
  s.bodies.push_back(b);
  Warnings w;
  auto world = World::create(s, w);
  ASSERT_FALSE(world.ok());
  EXPECT_NE(world.error().message.find("LoadLimits"), std::string::npos) << world.error().to_string();
}

// Integers beyond int: `steps = 1e12` was "must be non-negative", `modes = 2³¹` "at least 1".
TEST(HostileInput, IntegersOutOfRangeAreNamedAsSuch) {
  const Error a = parse_error(kScene, {"simulation.steps=1000000000000"});
  EXPECT_NE(a.message.find("out of range"), std::string::npos) << a.to_string();
  EXPECT_EQ(a.key, "simulation.steps");
  const Error b = parse_error(kScene, {"body.beam.modes=2147483648"});
  EXPECT_NE(b.message.find("out of range"), std::string::npos) << b.to_string();
}

// Non-finite values passed loading and failed at step 1 naming no file or key.
TEST(HostileInput, NonFiniteValuesAreRefusedAtLoadWithTheirKey) {
  const std::pair<std::string, std::string> cases[] = {
      {"body.beam.material.youngs_modulus=nan", "body.beam.material.youngs_modulus"},
      {"body.beam.material.density=inf", "body.beam.material.density"},
      {"body.beam.damping={alpha=nan}", "body.beam.damping.alpha"},
      {"body.beam.damping={beta=inf}", "body.beam.damping.beta"},
      {"simulation.dt=nan", "simulation.dt"},
      {"simulation.gravity=[0,0,inf]", "simulation.gravity"},
      {"body.beam.probes=[{name=\"p\",point=[nan,0,0]}]", "body.beam.probes[0].point"},
      {"body.beam.pins=[{box=[[nan,-1,-1],[0.001,1,1]]}]", "body.beam.pins[0].box"},
      {"body.beam.initial={velocity=[inf,0,0]}", "body.beam.initial.velocity"},
  };
  for (const auto& [set, key] : cases) {
    const Error e = parse_error(kScene, {set});
    EXPECT_EQ(e.key, key) << set << ": " << e.to_string();
  }
  // In the file itself, with its line.
  const Error f = parse_error(kScene + "[body.damping]\nalpha = -inf\n");
  EXPECT_EQ(f.line, 11) << f.to_string();
}

TEST(HostileInput, EmptyProbeNameIsRefused) {
  const Error e = parse_error(kScene, {"body.beam.probes=[{name=\"\",point=[1,0,0]}]"});
  EXPECT_EQ(e.key, "body.beam.probes[0].name") << e.to_string();
}

// Checked when the world is built, with the key and the line it came from.
TEST(HostileInput, ProbeFarFromTheBodyAndPlanesMissingItAreRefusedWithTheirLine) {
  const std::string dir = scratch();
  const std::string text = kScene + "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, -0.3333], [1, 0, 0, 0.5]]\n";
  const std::string path = write(dir, "planes.toml", text);
  Warnings w;
  auto a = World::load(path, {}, w);
  ASSERT_FALSE(a.ok());
  EXPECT_EQ(a.error().file, path);
  EXPECT_EQ(a.error().key, "body.beam.domains.planes") << a.error().to_string();
  EXPECT_EQ(a.error().line, 12) << a.error().to_string();
  EXPECT_NE(a.error().message.find("does not cut the body"), std::string::npos) << a.error().to_string();

  const std::string far = write(dir, "far.toml", kScene + "[[body.probes]]\nname = \"tip\"\npoint = [3, 0, 0]\n");
  auto b = World::load(far, {}, w);
  ASSERT_FALSE(b.ok());
  EXPECT_EQ(b.error().key, "body.beam.probes[0].point") << b.error().to_string();
  EXPECT_EQ(b.error().line, 12) << b.error().to_string();
  // A probe on the body's surface between vertices is fine.
  const std::string near = write(dir, "near.toml", kScene + "[[body.probes]]\nname = \"tip\"\npoint = [1, 0.05, 0.05]\n");
  auto c = World::load(near, {}, w);
  EXPECT_TRUE(c.ok()) << c.error().to_string();
  // A pin box that holds no vertex.
  auto e = World::load(near, {"body.beam.pins=[{box=[[5,5,5],[6,6,6]]}]"}, w);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.error().key, "body.beam.pins[0].box") << e.error().to_string();
  EXPECT_EQ(e.error().file, "--set") << e.error().to_string();
  // From --set, blamed on --set.
  auto d = World::load(near, {"body.beam.probes=[{name=\"tip\",point=[3,0,0]}]"}, w);
  ASSERT_FALSE(d.ok());
  EXPECT_EQ(d.error().file, "--set") << d.error().to_string();
}

// --- replays with a recomputed (valid) checksum ---------------------------------------------

// One full-space body of 1 vertex, no overrides, no rigids, two frames.
std::string small_replay(const std::string& path) {
  ReplayHeader h;
  h.scene_path = "s";
  h.dt = 0.01;
  h.threads = 1;
  h.bodies = {{"b", false, 1, {}}};
  auto w = ReplayWriter::open(path, h);
  EXPECT_TRUE(w.ok());
  for (int i = 0; i < 2; ++i) {
    WorldState s;
    s.step = i;
    s.time = 0.01 * i;
    s.bodies.resize(1);
    s.bodies[0].x = VecX::Ones(3);
    s.bodies[0].v = VecX::Zero(3);
    EXPECT_TRUE(w->append(s).ok());
  }
  EXPECT_TRUE(w->close().ok());
  return test::read_file(path);
}

// Header offsets of small_replay(): magic+version 8, path "s" 5, overrides 4, hash 8, dt 8,
// threads 4, body count 4, name "b" 5, kind 1, vertices 4, domains 4, detail levels 4, rigids 4
// → frames of 125 bytes (cut count 4, step, time, x, v, then the sleep state: flag 1, quiet time
// 8, bounds 48) at 63.
constexpr std::size_t kOverrides = 13, kDt = 25, kBodies = 37, kVertices = 47, kLevels = 55, kFrame = 125, kCutCount = 63,
                      kSecondFrameTime = 63 + kFrame + 4 + 8, kSleepFlag = 63 + 4 + 64, kQuietTime = kSleepFlag + 1;

template <class T>
std::string patched(std::string bytes, std::size_t at, T value) {
  std::memcpy(bytes.data() + at, &value, sizeof(T));
  const std::uint64_t sum = Hasher().bytes(bytes.data(), bytes.size() - 20).digest();  // the replay's FNV-1a
  std::memcpy(bytes.data() + bytes.size() - 8, &sum, 8);
  return bytes;
}

TEST(HostileInput, ReplayWithHostileCountsOrValuesIsRefused) {
  const std::string dir = scratch();
  const std::string good = small_replay((fs::path(dir) / "good.qrp").string());
  ASSERT_TRUE(read_replay((fs::path(dir) / "good.qrp").string()).ok());
  struct Case {
    const char* what;
    std::string bytes;
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Case cases[] = {
      {"overrides", patched<std::uint32_t>(good, kOverrides, 0xffffffffu)},
      {"bodies", patched<std::uint32_t>(good, kBodies, 0xffffffffu)},
      {"vertices", patched<std::int32_t>(good, kVertices, 0x7fffffff)},
      {"dt NaN", patched<double>(good, kDt, nan)},
      {"dt 0", patched<double>(good, kDt, 0.0)},
      {"dt < 0", patched<double>(good, kDt, -0.01)},
      {"frame time NaN", patched<double>(good, kSecondFrameTime, nan)},
      {"frame back in time", patched<double>(good, kSecondFrameTime, -1.0)},
      {"sleep flag 7", patched<std::uint8_t>(good, kSleepFlag, 7)},
      {"cut count", patched<std::uint32_t>(good, kCutCount, 0xffffffffu)},
      {"detail levels on a full-space body", patched<std::uint32_t>(good, kLevels, 2u)},
      {"detail level count", patched<std::uint32_t>(good, kLevels, 0xffffffffu)},
      {"rigid count", patched<std::int32_t>(good, kCutCount - 4, 0x7fffffff)},  // fuzz_replay: 146 GB per frame
      {"one cut of no body", patched<std::uint32_t>(good, kCutCount, 1u)},
      {"quiet time NaN", patched<double>(good, kQuietTime, nan)},
      {"quiet time < 0", patched<double>(good, kQuietTime, -1.0)},
      {"frame count", [&] {
         std::string b = good;
         const std::uint64_t frames = 1ull << 40;
         std::memcpy(b.data() + b.size() - 16, &frames, 8);
         return b;
       }()},
  };
  for (const Case& c : cases) {
    const std::string p = write(dir, "bad.qrp", c.bytes);
    auto r = read_replay(p);
    ASSERT_FALSE(r.ok()) << c.what;
    EXPECT_NE(r.error().message.find("not a valid quilt replay"), std::string::npos) << c.what << ": " << r.error().to_string();
  }
}

}  // namespace
}  // namespace quilt
