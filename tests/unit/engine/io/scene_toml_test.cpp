// Tests for the TOML scene reader (engine/io/scene_toml): one test per kind of bad input, each
// checking the message names the file, the 1-based line, the dotted key and the complaint;
// `--set` overrides; and the committed cantilever scene.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "quilt/engine/io/scene_toml.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

const std::string kName = "/tmp/quilt_scene_test/scene.toml";

/// 1-based line of the `occurrence`-th line of `text` containing `needle` (0 if none).
int line_with(const std::string& text, const std::string& needle, int occurrence = 1) {
  int line = 1;
  std::size_t start = 0;
  while (start <= text.size()) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    if (text.substr(start, end - start).find(needle) != std::string::npos && --occurrence == 0)
      return line;
    start = end + 1;
    ++line;
  }
  return 0;
}

/// A valid one-body scene; tests splice bad lines into it.
std::string scene(const std::string& simulation_extra = "", const std::string& body_extra = "",
                  const std::string& material_extra = "", const std::string& pin_extra = "") {
  return "# test scene\n"
         "[simulation]\n"
         "dt = 0.01\n"
         "steps = 10\n" +
         simulation_extra +
         "\n"
         "[[body]]\n"
         "name = \"beam\"\n"
         "mesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }\n" +
         body_extra +
         "\n"
         "[body.material]\n"
         "model = \"stvk\"\n"
         "youngs_modulus = 1e6\n"
         "poisson_ratio = 0.3\n" +
         material_extra +
         "\n"
         "[[body.pins]]\n"
         "box = [[-0.001, -1, -1], [0.001, 1, 1]]\n" +
         pin_extra +
         "\n"
         "[[body.probes]]\n"
         "name = \"tip\"\n"
         "point = [1.0, 0.05, 0.05]\n";
}

SceneDesc parse_ok(const std::string& text, const std::vector<std::string>& overrides = {},
                   const std::string& name = kName) {
  auto r = parse_scene(text, name, overrides);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string()) << "\n" << text;
  return r.ok() ? r.value() : SceneDesc{};
}

/// Parsing must fail with an error naming `file`, `line` (0: no line expected; -1: not
/// checked), `key` and containing `complaint`; the formatted message must carry them too.
void expect_error(const std::string& text, const std::vector<std::string>& overrides, int line,
                  const std::string& key, const std::string& complaint,
                  const std::string& file = kName) {
  auto r = parse_scene(text, kName, overrides);
  ASSERT_FALSE(r.ok()) << "parsed but should not:\n" << text;
  const Error& e = r.error();
  const std::string s = e.to_string();
  EXPECT_EQ(e.file, file) << s;
  if (line >= 0) {
    EXPECT_EQ(e.line, line) << s;
  }
  EXPECT_EQ(e.key, key) << s;
  EXPECT_NE(e.message.find(complaint), std::string::npos) << s;
  // Built stepwise: GCC 12 warns (-Wrestrict, a false positive) on ":" + std::to_string(...).
  const int shown_line = line < 0 ? e.line : line;
  std::string head = file;
  if (shown_line > 0) {
    head += ':';
    head += std::to_string(shown_line);
  }
  head += ": ";
  if (!key.empty()) {
    head += '\'';
    head += key;
    head += "': ";
  }
  EXPECT_EQ(s.rfind(head, 0), 0u) << "expected the message to start with \"" << head << "\": " << s;
}

TEST(SceneToml, BaseSceneParses) {
  const SceneDesc s = parse_ok(scene());
  EXPECT_EQ(s.path, kName);
  EXPECT_DOUBLE_EQ(s.settings.dt, 0.01);
  EXPECT_EQ(s.settings.steps, 10);
  // Unset keys keep their defaults.
  EXPECT_EQ(s.settings.max_substeps, WorldSettings{}.max_substeps);
  EXPECT_EQ(s.settings.linear_solver, SparseBackend::Auto);
  ASSERT_EQ(s.bodies.size(), 1u);
  const BodyDesc& b = s.bodies[0];
  EXPECT_EQ(b.name, "beam");
  EXPECT_TRUE(b.mesh.generated_box);
  EXPECT_EQ(b.mesh.box_cells, (std::array<int, 3>{4, 1, 1}));
  EXPECT_TRUE(b.mesh.box_origin.isZero());
  EXPECT_EQ(b.method, BodyMethod::Full);
  EXPECT_EQ(b.material.model, MaterialModel::StVK);
  EXPECT_DOUBLE_EQ(b.material.density, 1000.0);
  ASSERT_EQ(b.pins.size(), 1u);
  EXPECT_DOUBLE_EQ(b.pins[0].box_min.x(), -0.001);
  EXPECT_DOUBLE_EQ(b.pins[0].box_max.y(), 1.0);
  ASSERT_EQ(b.probes.size(), 1u);
  EXPECT_EQ(b.probes[0].name, "tip");
  EXPECT_DOUBLE_EQ(b.probes[0].point.y(), 0.05);
}

// --- missing required keys ----------------------------------------------------------------

TEST(SceneToml, MissingBodyName) {
  const std::string text =
      "[[body]]\n"
      "mesh = { box = [1, 1, 1], cells = [1, 1, 1] }\n";
  expect_error(text, {}, 1, "body[0]", "missing required key 'body[0].name'");
}

TEST(SceneToml, MissingBodyMesh) {
  const std::string text =
      "[simulation]\n"
      "dt = 0.01\n"
      "\n"
      "[[body]]\n"
      "name = \"beam\"\n";
  expect_error(text, {}, 4, "body.beam", "missing required key 'body.beam.mesh'");
}

TEST(SceneToml, MissingProbePoint) {
  std::string text = scene();
  text = text.substr(0, text.find("point = "));
  expect_error(text, {}, line_with(text, "[[body.probes]]"), "body.beam.probes[0]",
               "missing required key 'body.beam.probes[0].point'");
}

TEST(SceneToml, MissingPinBox) {
  const std::string text =
      "[[body]]\n"
      "name = \"beam\"\n"
      "mesh = { box = [1, 1, 1], cells = [1, 1, 1] }\n"
      "[[body.pins]]\n"
      "[[body.pins]]\n";
  expect_error(text, {}, 4, "body.beam.pins[0]", "missing required key 'body.beam.pins[0].box'");
}

TEST(SceneToml, MissingMeshBoxCells) {
  const std::string text = scene("", "", "");
  std::string t = text;
  t.replace(t.find(", cells = [4, 1, 1]"), std::string(", cells = [4, 1, 1]").size(), "");
  expect_error(t, {}, line_with(t, "mesh = "), "body.beam.mesh",
               "missing required key 'body.beam.mesh.cells'");
}

TEST(SceneToml, NoBodyAtAll) {
  expect_error("[simulation]\ndt = 0.01\n", {}, 0, "body", "at least one [[body]]");
}

// --- wrong types ----------------------------------------------------------------------------

TEST(SceneToml, StringWhereNumber) {
  const std::string text = scene("", "", "density = \"heavy\"\n");
  expect_error(text, {}, line_with(text, "density"), "body.beam.material.density",
               "expected a number");
}

TEST(SceneToml, StringWhereNumberInSimulation) {
  std::string text = scene();
  text.replace(text.find("dt = 0.01"), 9, "dt = \"0.01\"");
  expect_error(text, {}, 3, "simulation.dt", "expected a number");
}

TEST(SceneToml, ParallelModes) {
  EXPECT_EQ(parse_ok(scene()).settings.parallel, BodyParallelism::Auto);
  EXPECT_EQ(parse_ok(scene("parallel = \"bodies\"\n")).settings.parallel, BodyParallelism::Bodies);
  EXPECT_EQ(parse_ok(scene("parallel = \"domains\"\n")).settings.parallel, BodyParallelism::Domains);
  const std::string text = scene("parallel = \"threads\"\n");
  expect_error(text, {}, line_with(text, "parallel"), "simulation.parallel",
               "expected \"auto\", \"bodies\" or \"domains\", got \"threads\"");
}

TEST(SceneToml, PerDomainModesAllowZeroForARigidDomain) {
  const std::string rigid = scene() + "\n[[body.basis.domain]]\ndomain = 1\nmodes = 0\n";
  EXPECT_EQ(parse_ok(rigid).bodies[0].basis.domain_modes, (std::vector<std::pair<int, int>>{{1, 0}}));
  const std::string negative = scene() + "\n[[body.basis.domain]]\ndomain = 1\nmodes = -2\n";
  expect_error(negative, {}, line_with(negative, "modes = -2"), "body.beam.basis.domain[0].modes", "must be at least 0");
  const std::string missing = scene() + "\n[[body.basis.domain]]\ndomain = 1\n";
  expect_error(missing, {}, -1, "body.beam.basis.domain[0]", "missing 'modes'");
}

TEST(SceneToml, SpinModesKey) {
  EXPECT_TRUE(parse_ok(scene()).bodies[0].basis.spin_modes) << "on by default (they act on free bodies only)";
  const std::string off = scene() + "\n[body.basis]\nspin_modes = false\n";
  EXPECT_FALSE(parse_ok(off).bodies[0].basis.spin_modes);
  // The linear and complete bases have no pool of derivatives to add them to: asked for, refused;
  // left at the default, they simply do not apply.
  EXPECT_EQ(parse_ok(scene() + "\n[body.basis]\nmethod = \"linear\"\n").bodies[0].basis.method, BasisMethod::Linear);
  const std::string linear = scene() + "\n[body.basis]\nmethod = \"linear\"\nspin_modes = true\n";
  expect_error(linear, {}, line_with(linear, "spin_modes"), "body.beam.basis.spin_modes", "needs method");
  const std::string wrong = scene() + "\n[body.basis]\nspin_modes = 1\n";
  expect_error(wrong, {}, line_with(wrong, "spin_modes"), "body.beam.basis.spin_modes", "expected true or false");
}

TEST(SceneToml, CubatureFitKey) {
  const std::string base = scene("", "method = \"subspace\"\n") + "\n[body.cubature]\ndomain = \"optimized\"\n";
  EXPECT_EQ(parse_ok(base).bodies[0].cubature.fit, CubatureFit::Energy);
  EXPECT_EQ(parse_ok(base + "fit = \"force\"\n").bodies[0].cubature.fit, CubatureFit::Force);
  const std::string wrong = base + "fit = \"l1\"\n";
  expect_error(wrong, {}, line_with(wrong, "fit ="), "body.beam.cubature.fit", "expected \"energy\" or \"force\", got \"l1\"");
}

TEST(SceneToml, CubatureLinearKey) {
  const std::string base = scene("", "method = \"subspace\"\n") + "\n[body.cubature]\ndomain = \"optimized\"\n";
  EXPECT_EQ(parse_ok(base).bodies[0].cubature.linear, CubatureLinearPart::Exact);
  EXPECT_EQ(parse_ok(base + "linear = \"rule\"\n").bodies[0].cubature.linear, CubatureLinearPart::Rule);
  const std::string wrong = base + "linear = \"exakt\"\n";
  expect_error(wrong, {}, line_with(wrong, "linear ="), "body.beam.cubature.linear", "expected \"exact\" or \"rule\", got \"exakt\"");
}

TEST(SceneToml, NumberWhereTable) {
  const std::string text = scene("", "damping = 0.5\n");
  expect_error(text, {}, line_with(text, "damping"), "body.beam.damping", "expected a table");
}

TEST(SceneToml, NumberWhereTableTopLevel) {
  const std::string text = "solver = 3\n" + scene();
  expect_error(text, {}, 1, "solver", "expected a table");
}

TEST(SceneToml, ArrayOfTwoForVec3) {
  const std::string text = scene("gravity = [0.0, -9.81]\n");
  expect_error(text, {}, line_with(text, "gravity"), "simulation.gravity",
               "expected an array of 3 numbers");
}

TEST(SceneToml, FloatWhereInteger) {
  const std::string text = scene("max_substeps = 2.5\n");
  expect_error(text, {}, line_with(text, "max_substeps"), "simulation.max_substeps",
               "expected an integer");
}

TEST(SceneToml, NumberWhereBoolean) {
  const std::string text = scene() + "[solver]\nline_search = 1\n";
  expect_error(text, {}, line_with(text, "line_search"), "solver.line_search",
               "expected true or false");
}

TEST(SceneToml, PinBoxWithOneCorner) {
  std::string text = scene();
  text.replace(text.find("box = [[-0.001"), std::string("box = [[-0.001, -1, -1], [0.001, 1, 1]]").size(),
               "box = [[-0.001, -1, -1]]");
  expect_error(text, {}, line_with(text, "box = [["), "body.beam.pins[0].box",
               "expected [[xmin,ymin,zmin],[xmax,ymax,zmax]]");
}

// --- unknown keys ---------------------------------------------------------------------------

TEST(SceneToml, UnknownKeyTopLevel) {
  const std::string text = "title = \"x\"\n" + scene();
  expect_error(text, {}, 1, "title", "unknown key");
}

TEST(SceneToml, UnknownTableTopLevel) {
  // Later stages' tables are not accepted yet.
  const std::string text = scene() + "\n[contact]\nfriction = 0.5\n";
  expect_error(text, {}, line_with(text, "[contact]"), "contact", "unknown key");
}

TEST(SceneToml, UnknownKeyInSimulation) {
  const std::string text = scene("timestep = 0.01\n");
  expect_error(text, {}, line_with(text, "timestep"), "simulation.timestep", "unknown key");
}

TEST(SceneToml, UnknownKeyInBody) {
  const std::string text = scene("", "domans = 4\n");
  expect_error(text, {}, line_with(text, "domans"), "body.beam.domans", "unknown key");
}

TEST(SceneToml, UnknownKeyInMaterial) {
  const std::string text = scene("", "", "youngs_modulos = 2e6\n");
  expect_error(text, {}, line_with(text, "youngs_modulos"), "body.beam.material.youngs_modulos",
               "unknown key");
}

TEST(SceneToml, UnknownKeyInPins) {
  const std::string text = scene("", "", "", "boxx = 1\n");
  expect_error(text, {}, line_with(text, "boxx"), "body.beam.pins[0].boxx", "unknown key");
}

TEST(SceneToml, UnknownKeyInInlineMesh) {
  std::string text = scene();
  text.replace(text.find("cells = [4, 1, 1]"), 17, "cells = [4, 1, 1], size = 2");
  expect_error(text, {}, line_with(text, "mesh = "), "body.beam.mesh.size", "unknown key");
}

// --- mesh paths -----------------------------------------------------------------------------

TEST(SceneToml, MeshFileNotFound) {
  const std::string dir = test::scratch_dir("scene_toml");
  const std::string name = (fs::path(dir) / "scene.toml").string();
  std::string text = scene();
  text.replace(text.find("mesh = {"), std::string("mesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }").size(),
               "mesh = \"meshes/nosuch.msh\"");
  auto r = parse_scene(text, name);
  ASSERT_FALSE(r.ok());
  const Error& e = r.error();
  EXPECT_EQ(e.file, name);
  EXPECT_EQ(e.line, line_with(text, "mesh = "));
  EXPECT_EQ(e.key, "body.beam.mesh");
  // The message names the path the scene's directory resolved it to.
  EXPECT_NE(e.message.find("mesh file not found"), std::string::npos) << e.to_string();
  EXPECT_NE(e.message.find((fs::path(dir) / "meshes" / "nosuch.msh").string()), std::string::npos)
      << e.to_string();
}

TEST(SceneToml, MeshPathRelativeToScene) {
  const std::string dir = test::scratch_dir("scene_toml/rel");
  fs::create_directories(fs::path(dir) / "meshes");
  std::ofstream(fs::path(dir) / "meshes" / "beam.msh") << "placeholder\n";
  std::string text = scene();
  text.replace(text.find("mesh = {"), std::string("mesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }").size(),
               "mesh = \"meshes/../meshes/beam.msh\"");
  const SceneDesc s = parse_ok(text, {}, (fs::path(dir) / "scene.toml").string());
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_FALSE(s.bodies[0].mesh.generated_box);
  EXPECT_EQ(s.bodies[0].mesh.path, (fs::path(dir) / "meshes" / "beam.msh").lexically_normal().string());
}

TEST(SceneToml, MeshNeitherPathNorTable) {
  std::string text = scene();
  text.replace(text.find("mesh = {"), std::string("mesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }").size(),
               "mesh = 7");
  expect_error(text, {}, line_with(text, "mesh = "), "body.beam.mesh", "expected a file path");
}

TEST(SceneToml, MeshFractionalCells) {
  std::string text = scene();
  text.replace(text.find("cells = [4, 1, 1]"), 17, "cells = [4.5, 1, 1]");
  expect_error(text, {}, line_with(text, "mesh = "), "body.beam.mesh.cells",
               "cell counts must be positive integers");
}

// --- invalid values -------------------------------------------------------------------------

TEST(SceneToml, NegativeDt) {
  std::string text = scene();
  text.replace(text.find("dt = 0.01"), 9, "dt = -0.01");
  expect_error(text, {}, 3, "simulation.dt", "must be positive");
}

TEST(SceneToml, PoissonHalf) {
  std::string text = scene();
  text.replace(text.find("poisson_ratio = 0.3"), 19, "poisson_ratio = 0.5");
  expect_error(text, {}, line_with(text, "poisson_ratio"), "body.beam.material.poisson_ratio",
               "must lie in (-1, 0.5)");
}

TEST(SceneToml, NonPositiveYoungsModulus) {
  std::string text = scene();
  text.replace(text.find("youngs_modulus = 1e6"), 20, "youngs_modulus = 0");
  expect_error(text, {}, line_with(text, "youngs_modulus"), "body.beam.material.youngs_modulus",
               "must be positive (Pa)");
}

TEST(SceneToml, UnknownMaterialModel) {
  std::string text = scene();
  text.replace(text.find("model = \"stvk\""), 14, "model = \"mooney\"");
  expect_error(text, {}, line_with(text, "model = "), "body.beam.material.model",
               "expected \"stvk\", \"corotational\" or \"neohookean\", got \"mooney\"");
}

TEST(SceneToml, UnknownMethod) {
  const std::string text = scene("", "method = \"magic\"\n");
  expect_error(text, {}, line_with(text, "method"), "body.beam.method", "unknown method \"magic\"");
}

TEST(SceneToml, MultidomainNeedsDomains) {
  const std::string text = scene("", "method = \"multidomain\"\n");
  expect_error(text, {}, line_with(text, "method"), "body.beam.method",
               "method \"multidomain\" needs a [body.beam.domains] table");
}

TEST(SceneToml, SpringsNeedStiffness) {
  const std::string text = scene("", "method = \"springs\"\n[body.domains]\nmethod = \"metis\"\ncount = 2\n");
  expect_error(text, {}, line_with(text, "method = \"springs\""), "body.beam.method",
               "needs [body.beam.coupling] spring_stiffness");
}

TEST(SceneToml, UnknownInertia) {
  const std::string text = scene() + "[solver]\ninertia = \"lumped\"\n";
  expect_error(text, {}, line_with(text, "inertia"), "solver.inertia",
               "expected \"paper\" or \"exact\", got \"lumped\"");
}

TEST(SceneToml, DomainsDefaultToMultidomainAndSubspaceParses) {
  {
    auto s = parse_scene(scene("", "[body.domains]\nmethod = \"metis\"\ncount = 3\n"), "s.toml", {});
    ASSERT_TRUE(s.ok()) << s.error().to_string();
    EXPECT_EQ(s->bodies[0].method, BodyMethod::Multidomain);
  }
  {
    auto s = parse_scene(scene("", "method = \"subspace\"\nmodes = 12\n") + "[solver]\ninertia = \"exact\"\nnewton_iterations = 3\nreduced_solver = \"cholmod\"\n", "s.toml", {});
    ASSERT_TRUE(s.ok()) << s.error().to_string();
    EXPECT_EQ(s->bodies[0].method, BodyMethod::Subspace);
    EXPECT_EQ(s->bodies[0].basis.modes, 12);
    EXPECT_EQ(s->settings.inertia, InertiaModel::Exact);
    EXPECT_EQ(s->settings.newton_iterations, 3);
    EXPECT_EQ(s->settings.reduced_solver, ReducedSolver::Cholmod);
  }
}

TEST(SceneToml, MaxTurnParsesAndRefusesANegativeAngle) {
  {
    auto s = parse_scene(scene() + "[solver]\nmax_turn = 0.1\n", "s.toml", {});
    ASSERT_TRUE(s.ok()) << s.error().to_string();
    EXPECT_DOUBLE_EQ(s->settings.max_turn, 0.1);
    auto d = parse_scene(scene(), "s.toml", {});
    ASSERT_TRUE(d.ok());
    EXPECT_DOUBLE_EQ(d->settings.max_turn, 0.2);
  }
  const std::string text = scene() + "[solver]\nmax_turn = -0.5\n";
  expect_error(text, {}, line_with(text, "max_turn"), "solver.max_turn", "must be a non-negative angle");
}

TEST(SceneToml, UnknownLinearSolver) {
  const std::string text = scene() + "[solver]\nlinear_solver = \"umfpack\"\n";
  expect_error(text, {}, line_with(text, "linear_solver"), "solver.linear_solver",
               "expected \"auto\", \"cholmod\" or \"ldlt\", got \"umfpack\"");
}

TEST(SceneToml, NegativeDamping) {
  const std::string text = scene("", "damping = { alpha = -1.0 }\n");
  expect_error(text, {}, line_with(text, "damping"), "body.beam.damping.alpha", "must be non-negative");
}

TEST(SceneToml, PinBoxInverted) {
  std::string text = scene();
  text.replace(text.find("box = [[-0.001"), std::string("box = [[-0.001, -1, -1], [0.001, 1, 1]]").size(),
               "box = [[0.001, -1, -1], [-0.001, 1, 1]]");
  expect_error(text, {}, line_with(text, "box = [["), "body.beam.pins[0].box",
               "max corner is below min corner");
}

TEST(SceneToml, EmptyBodyName) {
  std::string text = scene();
  text.replace(text.find("name = \"beam\""), 13, "name = \"\"");
  expect_error(text, {}, line_with(text, "name = \"\""), "body[0].name", "must not be empty");
}

TEST(SceneToml, DuplicateBodyNames) {
  const std::string text = scene() +
                           "\n[[body]]\n"
                           "name = \"beam\"\n"
                           "mesh = { box = [1, 1, 1], cells = [1, 1, 1] }\n";
  expect_error(text, {}, line_with(text, "name = \"beam\"", 2), "body.beam.name",
               "duplicate body name \"beam\"");
}

TEST(SceneToml, DuplicateProbeNames) {
  const std::string text = scene() + "\n[[body.probes]]\nname = \"tip\"\npoint = [0, 0, 0]\n";
  expect_error(text, {}, line_with(text, "name = \"tip\"", 2), "body.beam.probes[1].name",
               "duplicate probe name \"tip\"");
}

TEST(SceneToml, TwoBodiesParseInOrder) {
  const std::string text = scene() +
                           "\n[[body]]\n"
                           "name = \"cube\"\n"
                           "mesh = { box = [1, 1, 1], cells = [2, 2, 2], origin = [2, 0, 0] }\n"
                           "method = \"full\"\n"
                           "[body.material]\n"
                           "model = \"corotational\"\n";
  const SceneDesc s = parse_ok(text);
  ASSERT_EQ(s.bodies.size(), 2u);
  EXPECT_EQ(s.bodies[0].name, "beam");
  EXPECT_EQ(s.bodies[0].material.model, MaterialModel::StVK);
  EXPECT_EQ(s.bodies[1].name, "cube");
  EXPECT_EQ(s.bodies[1].material.model, MaterialModel::Corotational);
  EXPECT_DOUBLE_EQ(s.bodies[1].mesh.box_origin.x(), 2.0);
  EXPECT_TRUE(s.bodies[1].pins.empty());
}

// --- TOML syntax ----------------------------------------------------------------------------

TEST(SceneToml, SyntaxErrorNamesLine) {
  std::string text = scene();
  text.replace(text.find("steps = 10"), 10, "steps = = 10");
  auto r = parse_scene(text, kName);
  ASSERT_FALSE(r.ok());
  const Error& e = r.error();
  EXPECT_EQ(e.file, kName);
  EXPECT_EQ(e.line, 4) << e.to_string();
  EXPECT_NE(e.message.find("TOML syntax error"), std::string::npos) << e.to_string();
  EXPECT_EQ(e.to_string().rfind(kName + ":4: ", 0), 0u) << e.to_string();
}

TEST(SceneToml, SyntaxErrorDuplicateKey) {
  const std::string text = scene("dt = 0.02\n");
  auto r = parse_scene(text, kName);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().file, kName);
  EXPECT_EQ(r.error().line, line_with(text, "dt = 0.02")) << r.error().to_string();
  EXPECT_NE(r.error().message.find("TOML"), std::string::npos) << r.error().to_string();
}

// --- --set overrides ------------------------------------------------------------------------

TEST(SceneOverride, ChangesYoungsModulusByBodyName) {
  const SceneDesc s = parse_ok(scene(), {"body.beam.material.youngs_modulus=2e6"});
  ASSERT_EQ(s.bodies.size(), 1u);
  EXPECT_DOUBLE_EQ(s.bodies[0].material.youngs_modulus, 2e6);
  EXPECT_DOUBLE_EQ(s.bodies[0].material.poisson_ratio, 0.3);  // siblings untouched
}

TEST(SceneOverride, ChangesDt) {
  const SceneDesc s = parse_ok(scene(), {"simulation.dt=0.005"});
  EXPECT_DOUBLE_EQ(s.settings.dt, 0.005);
  EXPECT_EQ(s.settings.steps, 10);
}

TEST(SceneOverride, CreatesMissingTable) {
  // The base scene has no [solver]; a bare word is taken as a string.
  const SceneDesc s = parse_ok(scene(), {"solver.linear_solver=ldlt"});
  EXPECT_EQ(s.settings.linear_solver, SparseBackend::SimplicialLdlt);
}

TEST(SceneOverride, ArrayAndBooleanLiterals) {
  const SceneDesc s =
      parse_ok(scene(), {"simulation.gravity=[0, -9.81, 0]", "solver.line_search=false",
                         "body.beam.material.model=\"neohookean\""});
  EXPECT_DOUBLE_EQ(s.settings.gravity.y(), -9.81);
  EXPECT_DOUBLE_EQ(s.settings.gravity.z(), 0.0);
  EXPECT_FALSE(s.settings.line_search);
  EXPECT_EQ(s.bodies[0].material.model, MaterialModel::NeoHookean);
}

TEST(SceneOverride, LaterOverrideWins) {
  const SceneDesc s = parse_ok(scene(), {"simulation.steps=5", "simulation.steps=7"});
  EXPECT_EQ(s.settings.steps, 7);
}

TEST(SceneOverride, OverriddenValueIsValidated) {
  expect_error(scene(), {"simulation.dt=-1"}, -1, "simulation.dt", "must be positive", "--set");
}

TEST(SceneOverride, UnknownKeyIsReported) {
  auto r = parse_scene(scene(), kName, {"simulation.dtt=0.005"});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().key, "simulation.dtt") << r.error().to_string();
  EXPECT_NE(r.error().message.find("unknown key"), std::string::npos) << r.error().to_string();
  // The culprit is the override, not a line of the scene file.
  EXPECT_EQ(r.error().file, "--set") << r.error().to_string();
}

TEST(SceneOverride, UnknownBareWordKeyIsReportedAsOverride) {
  // A bare-word value (not a TOML literal) has no source location of its own; the error must
  // still blame the override rather than some line of the scene file.
  auto r = parse_scene(scene(), kName, {"solver.linear_solvr=ldlt"});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().key, "solver.linear_solvr") << r.error().to_string();
  EXPECT_NE(r.error().message.find("unknown key"), std::string::npos) << r.error().to_string();
  EXPECT_EQ(r.error().file, "--set") << r.error().to_string();
}

TEST(SceneOverride, UnknownBodyIsNamed) {
  expect_error(scene(), {"body.nosuch.x=1"}, 0, "body.nosuch.x", "no body named \"nosuch\"",
               "--set");
}

TEST(SceneOverride, MissingEqualsIsAnError) {
  expect_error(scene(), {"simulation.dt"}, 0, "simulation.dt", "expected key=value", "--set");
}

TEST(SceneOverride, EmptySegmentIsAnError) {
  expect_error(scene(), {"simulation..dt=1"}, 0, "simulation..dt", "empty key segment", "--set");
}

TEST(SceneOverride, WrongTypeIsReported) {
  expect_error(scene(), {"simulation.steps=\"many\""}, -1, "simulation.steps", "expected an integer",
               "--set");
}

// --- the committed scene --------------------------------------------------------------------

TEST(SceneToml, CommittedCantileverLoads) {
  const std::string path = QUILT_SOURCE_DIR "/assets/scenes/cantilever.toml";
  auto r = load_scene(path);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  const SceneDesc& s = r.value();
  EXPECT_EQ(s.path, path);
  EXPECT_DOUBLE_EQ(s.settings.dt, 0.01);
  EXPECT_EQ(s.settings.steps, 150);
  EXPECT_EQ(s.settings.gravity, Vec3(0.0, 0.0, -9.81));
  EXPECT_EQ(s.settings.newton_iterations, 20);
  EXPECT_DOUBLE_EQ(s.settings.newton_tolerance, 1e-6);
  ASSERT_EQ(s.bodies.size(), 1u);
  const BodyDesc& b = s.bodies[0];
  EXPECT_EQ(b.name, "beam");
  EXPECT_TRUE(b.mesh.generated_box);
  EXPECT_EQ(b.mesh.box_size, Vec3(1.0, 0.1, 0.1));
  EXPECT_EQ(b.mesh.box_cells, (std::array<int, 3>{20, 2, 2}));
  EXPECT_EQ(b.method, BodyMethod::Full);
  EXPECT_EQ(b.material.model, MaterialModel::NeoHookean);
  EXPECT_DOUBLE_EQ(b.material.youngs_modulus, 2e7);
  EXPECT_DOUBLE_EQ(b.material.poisson_ratio, 0.3);
  EXPECT_DOUBLE_EQ(b.material.density, 1000.0);
  EXPECT_DOUBLE_EQ(b.damping.alpha, 0.0);
  EXPECT_DOUBLE_EQ(b.damping.beta, 0.002);
  ASSERT_EQ(b.pins.size(), 1u);
  EXPECT_EQ(b.pins[0].box_min, Vec3(-0.001, -1.0, -1.0));
  EXPECT_EQ(b.pins[0].box_max, Vec3(0.001, 1.0, 1.0));
  ASSERT_EQ(b.probes.size(), 1u);
  EXPECT_EQ(b.probes[0].name, "tip");
  EXPECT_EQ(b.probes[0].point, Vec3(1.0, 0.05, 0.05));
}

TEST(SceneToml, MissingSceneFile) {
  auto r = load_scene("/nonexistent/dir/scene.toml");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().file, "/nonexistent/dir/scene.toml");
  EXPECT_NE(r.error().message.find("cannot open"), std::string::npos) << r.error().to_string();
}

}  // namespace
}  // namespace quilt

// --- placement, camera, light, capture, rigid scenery (issue 6) --------------------------------

namespace quilt {
namespace {

TEST(SceneTomlScenery, InitialCameraLightCaptureAndRigidsParse) {
  const std::string text = scene("", "[body.initial]\ntranslation = [0, 0, 1]\nrotation_deg = [90, 0, 0]\n"
                                     "velocity = [1, 2, 3]\nangular_velocity = [0, 0, 2]\n") +
                           "\n[camera]\nposition = [3, -4, 2]\ntarget = [0.5, 0, 0]\nfov_deg = 40\n"
                           "\n[light]\ndirection = [0, 0, 2]\nambient = 0.3\n"
                           "\n[capture]\nwidth = 320\nheight = 200\nfps = 24\ndomain_colours = true\n"
                           "highlight_coupling = true\nground_z = -0.5\n"
                           "\n[[rigid]]\nname = \"floor\"\nshape = \"plane\"\nnormal = [0, 0, 2]\noffset = -0.1\n"
                           "\n[[rigid]]\nname = \"crate\"\nshape = \"box\"\nhalf_extents = [0.1, 0.2, 0.3]\n"
                           "position = [0, 0, 1]\nrotation_deg = [0, 0, 45]\nmass = 2\nfriction = 0.8\n"
                           "restitution = 0.1\nvelocity = [0, 0, -1]\n"
                           "\n[[rigid]]\nname = \"pill\"\nshape = \"capsule\"\nradius = 0.05\nheight = 0.2\n";
  const SceneDesc s = parse_ok(text);
  const BodyInitial& in = s.bodies[0].initial;
  EXPECT_EQ(in.translation, Vec3(0, 0, 1));
  EXPECT_EQ(in.rotation_deg, Vec3(90, 0, 0));
  EXPECT_EQ(in.velocity, Vec3(1, 2, 3));
  EXPECT_EQ(in.angular_velocity, Vec3(0, 0, 2));
  EXPECT_TRUE(s.camera.given);
  EXPECT_EQ(s.camera.position, Vec3(3, -4, 2));
  EXPECT_DOUBLE_EQ(s.camera.fov_deg, 40.0);
  EXPECT_TRUE(s.light.has_direction);
  EXPECT_EQ(s.light.direction, Vec3(0, 0, 1));  // normalised
  EXPECT_DOUBLE_EQ(s.light.ambient, 0.3);
  EXPECT_EQ(s.capture.width, 320);
  EXPECT_EQ(s.capture.height, 200);
  EXPECT_DOUBLE_EQ(s.capture.fps, 24.0);
  EXPECT_TRUE(s.capture.domain_colours && s.capture.highlight_coupling && s.capture.has_ground_z);
  ASSERT_EQ(s.rigids.size(), 3u);
  EXPECT_EQ(s.rigids[0].shape, RigidShape::Plane);
  EXPECT_EQ(s.rigids[0].normal, Vec3(0, 0, 1));
  EXPECT_DOUBLE_EQ(s.rigids[0].offset, -0.1);
  EXPECT_EQ(s.rigids[1].shape, RigidShape::Box);
  EXPECT_EQ(s.rigids[1].half_extents, Vec3(0.1, 0.2, 0.3));
  EXPECT_DOUBLE_EQ(s.rigids[1].mass, 2.0);
  EXPECT_EQ(s.rigids[1].velocity, Vec3(0, 0, -1));
  EXPECT_EQ(s.rigids[2].shape, RigidShape::Capsule);
  EXPECT_DOUBLE_EQ(s.rigids[2].mass, 0.0);
  // Defaults when the tables are absent.
  const SceneDesc d = parse_ok(scene());
  EXPECT_FALSE(d.camera.given);
  EXPECT_EQ(d.capture.width, 640);
  EXPECT_TRUE(d.rigids.empty());
  EXPECT_NE(d.source_hash, s.source_hash);
}

TEST(SceneTomlScenery, SourceHashCoversOverrides) {
  EXPECT_EQ(parse_ok(scene()).source_hash, parse_ok(scene()).source_hash);
  EXPECT_NE(parse_ok(scene()).source_hash, parse_ok(scene(), {"simulation.dt=0.02"}).source_hash);
}

TEST(SceneTomlScenery, UnknownKeyInInitial) {
  const std::string text = scene("", "[body.initial]\nrotation = [0, 0, 1]\n");
  expect_error(text, {}, line_with(text, "rotation ="), "body.beam.initial.rotation", "unknown key");
}

TEST(SceneTomlScenery, InitialVelocityWrongType) {
  const std::string text = scene("", "[body.initial]\nvelocity = 3\n");
  expect_error(text, {}, line_with(text, "velocity ="), "body.beam.initial.velocity", "expected an array of 3 numbers");
}

TEST(SceneTomlScenery, CameraNeedsTarget) {
  const std::string text = scene() + "\n[camera]\nposition = [1, 2, 3]\n";
  expect_error(text, {}, line_with(text, "[camera]"), "camera", "missing required key 'camera.target'");
}

TEST(SceneTomlScenery, CameraUpParallelToView) {
  const std::string text = scene() + "\n[camera]\nposition = [0, 0, 3]\ntarget = [0, 0, 0]\n";
  expect_error(text, {}, -1, "camera.up", "not parallel to the view direction");
}

TEST(SceneTomlScenery, CaptureWidthWrongType) {
  const std::string text = scene() + "\n[capture]\nwidth = 320.5\n";
  expect_error(text, {}, line_with(text, "width ="), "capture.width", "expected an integer");
}

TEST(SceneTomlScenery, UnknownKeyInLight) {
  const std::string text = scene() + "\n[light]\ncolour = [1, 1, 1]\n";
  expect_error(text, {}, line_with(text, "colour ="), "light.colour", "unknown key");
}

TEST(SceneTomlScenery, RigidNeedsShape) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"floor\"\n";
  expect_error(text, {}, line_with(text, "[[rigid]]"), "rigid.floor", "missing required key 'rigid.floor.shape'");
}

TEST(SceneTomlScenery, RigidUnknownShape) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"x\"\nshape = \"cone\"\n";
  expect_error(text, {}, line_with(text, "shape ="), "rigid.x.shape", "expected \"plane\", \"box\"");
}

TEST(SceneTomlScenery, KeyOfAnotherShapeIsUnknown) {
  // A sphere has no half extents: the typo-like mistake must not pass silently.
  const std::string text = scene() + "\n[[rigid]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.1\nhalf_extents = [1, 1, 1]\n";
  expect_error(text, {}, line_with(text, "half_extents"), "rigid.ball.half_extents", "unknown key");
}

TEST(SceneTomlScenery, MassOnAPlaneIsAnError) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"floor\"\nshape = \"plane\"\nnormal = [0, 0, 1]\nmass = 1\n";
  expect_error(text, {}, line_with(text, "mass ="), "rigid.floor.mass", "static scenery");
}

TEST(SceneTomlScenery, StaticBodyWithVelocity) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"b\"\nshape = \"box\"\nhalf_extents = [1, 1, 1]\nvelocity = [1, 0, 0]\n";
  expect_error(text, {}, line_with(text, "velocity ="), "rigid.b.velocity", "cannot move");
}

TEST(SceneTomlScenery, RigidMeshNotFound) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"rock\"\nshape = \"mesh\"\nmesh = \"nosuch.obj\"\n";
  expect_error(text, {}, line_with(text, "mesh = \"nosuch"), "rigid.rock.mesh", "mesh file not found");
}

TEST(SceneTomlScenery, DuplicateRigidNames) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1\n" +
                           "\n[[rigid]]\nname = \"a\"\nshape = \"sphere\"\nradius = 1\n";
  expect_error(text, {}, line_with(text, "name = \"a\"", 2), "rigid.a.name", "duplicate rigid name");
}

TEST(SceneTomlScenery, OverrideAddressesRigidByName) {
  const std::string text = scene() + "\n[[rigid]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.1\nmass = 1\n";
  const SceneDesc s = parse_ok(text, {"rigid.ball.radius=0.25", "rigid.ball.position=[0,0,2]"});
  EXPECT_DOUBLE_EQ(s.rigids[0].radius, 0.25);
  EXPECT_EQ(s.rigids[0].position, Vec3(0, 0, 2));
  auto r = parse_scene(text, kName, {"rigid.rock.radius=1"});
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().message.find("no rigid named \"rock\""), std::string::npos) << r.error().to_string();
}

TEST(SceneTomlScenery, TetrahedralizeNeedsASurfaceMesh) {
  const std::string text = scene("", "[body.tetrahedralize]\nmax_volume = 0.1\n");
  expect_error(text, {}, line_with(text, "[body.tetrahedralize]"), "body.beam.tetrahedralize", "triangle surface");
}

TEST(SceneTomlScenery, RenderSurfaceMustBeATriangleMesh) {
  const std::string dir = test::scratch_dir("scene_toml/surface");
  std::ofstream(fs::path(dir) / "skin.msh") << "placeholder\n";
  const std::string text = scene("", "surface = \"skin.msh\"\n");
  auto r = parse_scene(text, (fs::path(dir) / "scene.toml").string());
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().key, "body.beam.surface");
  EXPECT_NE(r.error().message.find("expected a triangle surface"), std::string::npos) << r.error().to_string();
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// [[events]] and `--cut`: each bad field is refused naming its key (or the --cut text).
TEST(SceneEvents, CutEventsAreCheckedByKeyAndCutSpecsByField) {
  const std::string body =
      "[[body]]\nname = \"bar\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [8, 1, 1] }\nmethod = \"multidomain\"\n"
      "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.2]]\n"
      "[[body.full_space]]\nbox = [[0.149, -1, -1], [0.251, 1, 1]]\n"
      "[[body]]\nname = \"plain\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [8, 1, 1] }\n";
  auto event = [&](const std::string& fields) { return body + "[[events]]\n" + fields; };
  const std::string good = "time = 0.5\naction = \"cut\"\nbody = \"bar\"\npoint = [0.2, 0.05, 0.05]\nnormal = [1, 0, 0]\n";
  auto ok = parse_scene(event(good) + "[[events]]\ntime = 0.1\naction = \"cut\"\nbody = \"bar\"\npoint = [0.2, 0, 0]\n"
                                      "normal = [0, 0, 1]\nradius = 0.02\n",
                        "events.toml");
  ASSERT_TRUE(ok.ok()) << ok.error().to_string();
  ASSERT_EQ(ok->events.size(), 2u);
  EXPECT_EQ(ok->events[0].time, 0.1);  // in time order
  EXPECT_EQ(ok->events[0].radius, 0.02);
  EXPECT_EQ(ok->events[1].body, "bar");
  const std::pair<std::string, std::string> bad[] = {
      {"action = \"cut\"\nbody = \"bar\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\n", "events[0].time"},
      {"time = -1\naction = \"cut\"\nbody = \"bar\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\n", "events[0].time"},
      {"time = 1\naction = \"melt\"\nbody = \"bar\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\n", "events[0].action"},
      {"time = 1\naction = \"cut\"\nbody = \"nobody\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\n", "events[0].body"},
      {"time = 1\naction = \"cut\"\nbody = \"plain\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\n", "events[0].body"},
      {"time = 1\naction = \"cut\"\nbody = \"bar\"\npoint = [0, 0, 0]\nnormal = [0, 0, 0]\n", "events[0].normal"},
      {"time = 1\naction = \"cut\"\nbody = \"bar\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\nradius = -1\n", "events[0].radius"},
      {"time = 1\naction = \"cut\"\nbody = \"bar\"\npoint = [0, 0, 0]\nnormal = [1, 0, 0]\nspeed = 3\n", "events[0].speed"},
  };
  for (const auto& [fields, key] : bad) {
    auto r = parse_scene(event(fields), "events.toml");
    ASSERT_FALSE(r.ok()) << fields;
    EXPECT_NE(r.error().to_string().find(key), std::string::npos) << r.error().to_string();
  }

  SceneDesc s = ok.value();
  EXPECT_TRUE(add_cut_event(s, "0.3:bar:0.2,0.05,0.05:1,0,0").ok());
  EXPECT_TRUE(add_cut_event(s, "0:bar:0.2,0.05,0.05:1,0,0:0.01").ok());
  ASSERT_EQ(s.events.size(), 4u);
  EXPECT_EQ(s.events[0].time, 0.0);
  EXPECT_EQ(s.events[2].time, 0.3);
  for (const char* spec : {"", "0.3:bar", "x:bar:0,0,0:1,0,0", "-1:bar:0,0,0:1,0,0", "0.3:bar:0,0:1,0,0",
                           "0.3:bar:0,0,0,0:1,0,0", "0.3:bar:0,0,nan:1,0,0", "0.3:bar:0,0,0:0,0,0", "0.3:bar:0,0,0:1,0,0:-2",
                           "0.3:bar:0,0,0:1,0,0:1:2", "0.3:nobody:0,0,0:1,0,0", "0.3:plain:0,0,0:1,0,0", "1e400:bar:0,0,0:1,0,0"}) {
    auto st = add_cut_event(s, spec);
    ASSERT_FALSE(st.ok()) << spec;
    EXPECT_EQ(st.error().file, "--cut") << spec;
  }
  EXPECT_EQ(s.events.size(), 4u);
}

}  // namespace
}  // namespace quilt
