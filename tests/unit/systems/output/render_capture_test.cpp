// RenderCapture on a two-domain beam seen side-on through a scene's [camera]: the body is where
// the camera looks, the background elsewhere, each domain has its own colour and the coupling
// elements are highlighted. Skipped where EGL gives no context.
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdlib>
#include <filesystem>

#include "quilt/engine/render/png_writer.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "systems/output/render_capture.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

// 0.4 × 0.1 × 0.1 m, cut at x = 0.2: domain 0 holds x ≤ 0.2, domain 1 x ≥ 0.3, and the cells in
// between are coupling elements. The camera looks along +y at the beam's middle: with a 30°
// vertical field of view from 1.2 m, the 200-pixel-wide image spans x ∈ [−0.44, 0.84] m.
const char* kScene = R"(
[simulation]
dt = 0.01
gravity = [0, 0, 0]

[[body]]
name = "beam"
mesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }
modes = 4
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]

[camera]
position = [0.2, -1.2, 0.05]
target = [0.2, 0.0, 0.05]
fov_deg = 15

[light]
direction = [0.2, -0.5, 1.0]

[capture]
width = 200
height = 100
ground = false
domain_colours = true
)";

int column_of(double x_world) { return static_cast<int>(100.0 + 200.0 * (x_world - 0.2) / (2 * 0.31597)); }

int argmax(const std::uint8_t* p) { return p[0] >= p[1] && p[0] >= p[2] ? 0 : (p[1] >= p[2] ? 1 : 2); }
int argmax(const Vec3& c) {
  Eigen::Index i = 0;
  c.maxCoeff(&i);
  return static_cast<int>(i);
}
int distance(const std::uint8_t* a, const std::uint8_t* b) {
  return std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2]);
}

class RenderCaptureTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const std::string dir = test::scratch_dir("render_capture");
    auto scene = parse_scene(kScene, dir + "/scene.toml");
    ASSERT_TRUE(scene.ok()) << scene.error().to_string();
    scene_ = scene.value();
    Warnings warnings;
    auto world = World::create(scene_, warnings);
    ASSERT_TRUE(world.ok()) << world.error().to_string();
    world_ = std::move(world.value());
  }
  Result<RgbImage> render(bool highlight) {
    CaptureSettings cs = capture_settings_from_scene(scene_);
    cs.highlight_coupling = highlight;
    auto cap = RenderCapture::create(*world_, cs);
    if (!cap.ok()) return cap.error();
    return cap->render(*world_);
  }
  SceneDesc scene_;
  std::unique_ptr<World> world_;
};

TEST_F(RenderCaptureTest, DomainsHaveDistinctColoursWhereTheCameraLooks) {
  auto img = render(false);
  if (!img.ok() && img.error().message.rfind("EGL:", 0) == 0) GTEST_SKIP() << img.error().to_string();
  ASSERT_TRUE(img.ok()) << img.error().to_string();
  ASSERT_EQ(img->width, 200);
  ASSERT_EQ(img->height, 100);
  EXPECT_TRUE(save_png(test::scratch_dir("render_capture") + "/domains.png", *img).ok());
  const std::uint8_t* sky = img->pixel(1, 50);  // same row: the sky is a vertical gradient
  const std::uint8_t* left = img->pixel(column_of(0.05), 50);
  const std::uint8_t* right = img->pixel(column_of(0.37), 50);
  // Background beyond the beam's ends (no ground drawn): the sky, bluish; above it, no body.
  EXPECT_LT(distance(img->pixel(100, 5), img->pixel(1, 5)), 12);
  for (const std::uint8_t* bg : {img->pixel(column_of(-0.07), 50), img->pixel(column_of(0.47), 50)}) {
    EXPECT_LT(distance(bg, sky), 12);
    EXPECT_EQ(argmax(bg), 2);
  }
  // The body covers both sample points, and each shows its own domain's hue.
  EXPECT_GT(distance(left, sky), 80);
  EXPECT_GT(distance(right, sky), 80);
  EXPECT_GT(distance(left, right), 80) << "domain colours are not distinct";
  EXPECT_EQ(argmax(left), argmax(RenderCapture::domain_colour(0)));
  EXPECT_EQ(argmax(right), argmax(RenderCapture::domain_colour(1)));
}

TEST_F(RenderCaptureTest, CouplingElementsAreHighlighted) {
  auto plain = render(false);
  if (!plain.ok() && plain.error().message.rfind("EGL:", 0) == 0) GTEST_SKIP() << plain.error().to_string();
  ASSERT_TRUE(plain.ok()) << plain.error().to_string();
  auto lit = render(true);
  ASSERT_TRUE(lit.ok()) << lit.error().to_string();
  // The coupling cell x ∈ [0.2, 0.3] turns yellow (red and green well above blue); the
  // domains' own cells keep their colour.
  const std::uint8_t* c = lit->pixel(column_of(0.25), 50);
  EXPECT_GT(int(c[0]), int(c[2]) + 60);
  EXPECT_GT(int(c[1]), int(c[2]) + 60);
  EXPECT_GT(distance(c, plain->pixel(column_of(0.25), 50)), 30);
  EXPECT_LT(distance(lit->pixel(column_of(0.05), 50), plain->pixel(column_of(0.05), 50)), 6);
  EXPECT_LT(distance(lit->pixel(column_of(0.37), 50), plain->pixel(column_of(0.37), 50)), 6);
}

// A rigid body added while the world runs is drawn like a scene's own. The capture used to look
// each rigid body up in the scene's [[rigid]] list by index, past its end for added ones.
TEST_F(RenderCaptureTest, RigidBodiesAddedAtRuntimeAreDrawn) {
  Warnings warnings;
  CreateOptions o;
  o.rigid_scenery = true;
  auto made = World::create(scene_, warnings, o);
  ASSERT_TRUE(made.ok()) << made.error().to_string();
  World& w = *made.value();
  RigidDesc box;
  box.name = "crate";
  box.shape = RigidShape::Box;
  box.half_extents = Vec3(0.04, 0.04, 0.04);
  box.position = Vec3(-0.25, 0.0, 0.05);
  const auto id = w.add_rigid(box, warnings);
  ASSERT_TRUE(id.ok()) << id.error().to_string();
  CaptureSettings cs = capture_settings_from_scene(scene_);
  auto cap = RenderCapture::create(w, cs);
  if (!cap.ok() && cap.error().message.rfind("EGL:", 0) == 0) GTEST_SKIP() << cap.error().to_string();
  ASSERT_TRUE(cap.ok()) << cap.error().to_string();
  std::vector<Mat3X> rigid;
  cap->rigid_positions(w, rigid);
  ASSERT_EQ(rigid.size(), 1u);
  EXPECT_EQ(rigid[0].cols(), 24);  // a box: four corners per face, for flat shading
  auto img = cap->render(w);
  ASSERT_TRUE(img.ok()) << img.error().to_string();
  const std::uint8_t* sky = img->pixel(1, 50);
  EXPECT_GT(distance(img->pixel(column_of(-0.25), 50), sky), 30) << "the crate is not drawn";
  EXPECT_LT(distance(img->pixel(column_of(-0.07), 50), sky), 12);  // beside it, still the sky
}

}  // namespace
}  // namespace quilt
