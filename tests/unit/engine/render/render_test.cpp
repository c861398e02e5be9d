// Boundary faces of tet meshes, frame_bounds, offscreen rendering (skipped where EGL gives no
// context) and PNG output.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <set>
#include <string>

#include <Eigen/Geometry>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/engine/render/png_writer.hpp"
#include "quilt/engine/fem/boundary_faces.hpp"
#include "quilt/engine/render/egl_context.hpp"
#include "quilt/engine/render/mesh_renderer.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

TEST(BoundaryFaces, SingleTetHasFourOutwardFaces) {
  TetMesh m;
  m.rest_positions.resize(3, 4);
  m.rest_positions << 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1;
  m.tets = {{0, 1, 2, 3}};
  const auto faces = compute_boundary_faces(m);
  ASSERT_EQ(faces.size(), 4u);
  const Vec3 centroid = m.rest_positions.rowwise().mean();
  for (const auto& f : faces) {
    const Vec3 a = m.rest_positions.col(f[0]), b = m.rest_positions.col(f[1]), c = m.rest_positions.col(f[2]);
    EXPECT_GT((b - a).cross(c - a).dot((a + b + c) / 3.0 - centroid), 0.0);
  }
}

TEST(BoundaryFaces, BoxCountAndOutwardNormals) {
  const int nx = 3, ny = 2, nz = 4;
  const Vec3 size(0.6, 0.2, 0.8);
  const TetMesh m = make_box_tet_mesh(size, nx, ny, nz);
  const auto faces = compute_boundary_faces(m);
  ASSERT_EQ(static_cast<int>(faces.size()), 2 * (2 * nx * ny + 2 * ny * nz + 2 * nx * nz));
  std::set<std::array<int, 3>> unique;
  for (const auto& f : faces) {
    const Vec3 a = m.rest_positions.col(f[0]), b = m.rest_positions.col(f[1]), c = m.rest_positions.col(f[2]);
    const Vec3 n = (b - a).cross(c - a);
    ASSERT_GT(n.norm(), 0.0);
    const Vec3 centroid = (a + b + c) / 3.0;
    // Each face lies in one side of the box; its normal is that side's outward axis.
    int sides = 0;
    for (int d = 0; d < 3; ++d) {
      const double tol = 1e-12;
      if (std::abs(centroid(d)) < tol) {
        ++sides;
        EXPECT_LT(n(d), 0.0);
        EXPECT_NEAR(n.normalized()(d), -1.0, 1e-12);
      } else if (std::abs(centroid(d) - size(d)) < tol) {
        ++sides;
        EXPECT_GT(n(d), 0.0);
        EXPECT_NEAR(n.normalized()(d), 1.0, 1e-12);
      }
    }
    EXPECT_EQ(sides, 1) << "face not on the box surface";
    auto key = f;
    std::sort(key.begin(), key.end());
    EXPECT_TRUE(unique.insert(key).second) << "duplicate face";
  }
}

TEST(FrameBounds, BoxCornersAreInView) {
  const Vec3 lo(0, 0, -1), hi(1, 0.1, 0.1);
  const double aspect = 16.0 / 9.0, fov = 35.0;
  const Camera cam = frame_bounds(lo, hi, aspect, fov);
  const Vec3 f = (cam.target - cam.position).normalized();
  const Vec3 r = f.cross(cam.up).normalized(), u = r.cross(f);
  EXPECT_GT(cam.position.z(), hi.z());  // from above
  const double ty = std::tan(0.5 * fov * 3.14159265358979 / 180.0), tx = ty * aspect;
  double widest = 0;
  for (int i = 0; i < 8; ++i) {
    const Vec3 p(i & 1 ? hi.x() : lo.x(), i & 2 ? hi.y() : lo.y(), i & 4 ? hi.z() : lo.z());
    const Vec3 d = p - cam.position;
    const double depth = d.dot(f);
    ASSERT_GT(depth, 0.0);
    const double x = d.dot(r) / (depth * tx), y = d.dot(u) / (depth * ty);
    EXPECT_LE(std::abs(x), 1.0) << "corner " << i;
    EXPECT_LE(std::abs(y), 1.0) << "corner " << i;
    widest = std::max({widest, std::abs(x), std::abs(y)});
  }
  EXPECT_GT(widest, 0.7);  // and it fills the frame, not a speck in the middle
}

std::string read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::uint32_t be32(const std::string& s, std::size_t at) {
  return (std::uint32_t(std::uint8_t(s[at])) << 24) | (std::uint32_t(std::uint8_t(s[at + 1])) << 16) |
         (std::uint32_t(std::uint8_t(s[at + 2])) << 8) | std::uint32_t(std::uint8_t(s[at + 3]));
}

TEST(PngWriter, SignatureAndHeader) {
  RgbImage img;
  img.width = 7;
  img.height = 3;
  img.pixels.resize(7 * 3 * 3);
  for (std::size_t i = 0; i < img.pixels.size(); ++i) img.pixels[i] = static_cast<std::uint8_t>(i * 11);
  const std::string path = test::scratch_dir("render") + "/png_header.png";
  ASSERT_TRUE(save_png(path, img).ok());
  const std::string s = read_bytes(path);
  ASSERT_GE(s.size(), 33u);
  EXPECT_EQ(s.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  EXPECT_EQ(s.substr(12, 4), "IHDR");
  EXPECT_EQ(be32(s, 16), 7u);
  EXPECT_EQ(be32(s, 20), 3u);
  EXPECT_EQ(static_cast<int>(s[24]), 8);  // bit depth
  EXPECT_EQ(static_cast<int>(s[25]), 2);  // colour type RGB
  EXPECT_EQ(s.substr(s.size() - 8, 4), "IEND");
  EXPECT_FALSE(std::ifstream(temporary_path_for(path)).good());
}

TEST(PngWriter, RejectsWrongBufferSize) {
  RgbImage img;
  img.width = 4;
  img.height = 4;
  img.pixels.resize(10);
  EXPECT_FALSE(encode_png(img).ok());
}

class Render : public ::testing::Test {
 protected:
  void SetUp() override {
    auto ctx = EglContext::create(160, 90);
    if (!ctx.ok()) GTEST_SKIP() << "no headless GL: " << ctx.error().to_string();
    RenderSettings s;
    s.width = 160;
    s.height = 90;
    auto r = MeshRenderer::create(*ctx, s);
    ASSERT_TRUE(r.ok()) << r.error().to_string();
    context_.emplace(std::move(ctx.value()));
    renderer_.emplace(std::move(r.value()));
  }
  void TearDown() override {
    renderer_.reset();  // GL objects before their context
    context_.reset();
  }
  FrameDesc box_frame() {
    mesh_ = make_box_tet_mesh(Vec3(1.0, 0.4, 0.3), 4, 2, 2);
    faces_ = compute_boundary_faces(mesh_);
    FrameDesc f;
    f.camera = frame_bounds(Vec3::Zero(), Vec3(1.0, 0.4, 0.3), 16.0 / 9.0);
    f.ground_z = 0.0;
    SurfaceView v;
    v.positions = &mesh_.rest_positions;
    v.faces = &faces_;
    f.surfaces.push_back(v);
    return f;
  }
  static bool same(const std::uint8_t* a, const std::uint8_t* b) { return a[0] == b[0] && a[1] == b[1] && a[2] == b[2]; }

  std::optional<EglContext> context_;
  std::optional<MeshRenderer> renderer_;
  TetMesh mesh_;
  std::vector<std::array<int, 3>> faces_;
};

TEST_F(Render, BoxIsVisibleAgainstTheBackground) {
  auto img = renderer_->render(box_frame());
  ASSERT_TRUE(img.ok()) << img.error().to_string();
  ASSERT_EQ(img->width, 160);
  ASSERT_EQ(img->height, 90);
  ASSERT_EQ(img->pixels.size(), 160u * 90u * 3u);
  const std::uint8_t* centre = img->pixel(80, 45);
  const std::uint8_t* corner = img->pixel(0, 0);
  EXPECT_FALSE(same(centre, corner)) << "centre pixel is the background colour";
  std::set<std::uint32_t> colours;
  for (std::size_t i = 0; i < img->pixels.size(); i += 3)
    colours.insert((img->pixels[i] << 16) | (img->pixels[i + 1] << 8) | img->pixels[i + 2]);
  EXPECT_GT(colours.size(), 50u) << "image is (nearly) uniform";
  // Top-down rows: the sky (top) is bluer than it is red; the ground (bottom) is grey.
  EXPECT_GT(int(corner[2]), int(corner[0]));
  // The body's terracotta default colour dominates the centre: red above blue.
  EXPECT_GT(int(centre[0]), int(centre[2]));
  const std::string path = test::scratch_dir("render") + "/box.png";
  EXPECT_TRUE(save_png(path, *img).ok());
}

TEST_F(Render, HighlightAndVertexColoursChangeTheImage) {
  FrameDesc f = box_frame();
  auto plain = renderer_->render(f);
  ASSERT_TRUE(plain.ok()) << plain.error().to_string();
  std::vector<int> all(faces_.size());
  for (std::size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int>(i);
  f.surfaces[0].highlighted = &all;
  auto lit = renderer_->render(f);
  ASSERT_TRUE(lit.ok());
  EXPECT_NE(plain->pixels, lit->pixels);
  f.surfaces[0].highlighted = nullptr;
  Mat3X colours = Mat3X::Zero(3, mesh_.vertex_count());
  colours.row(1).setConstant(0.8);  // green
  f.surfaces[0].vertex_colours = &colours;
  auto green = renderer_->render(f);
  ASSERT_TRUE(green.ok());
  const std::uint8_t* c = green->pixel(80, 45);
  EXPECT_GT(int(c[1]), int(c[0]));
}

TEST_F(Render, RejectsNonFinitePositionsAndBadIndices) {
  FrameDesc f = box_frame();
  Mat3X bad = mesh_.rest_positions;
  bad(2, 3) = std::nan("");
  f.surfaces[0].positions = &bad;
  EXPECT_FALSE(renderer_->render(f).ok());
  f.surfaces[0].positions = &mesh_.rest_positions;
  std::vector<std::array<int, 3>> oob = {{0, 1, mesh_.vertex_count()}};
  f.surfaces[0].faces = &oob;
  EXPECT_FALSE(renderer_->render(f).ok());
}

}  // namespace
}  // namespace quilt
