// Scenes with triangle surfaces: a body given only a closed surface is tetrahedralized (and
// cached), and a detailed render surface rides the tets through its barycentric embedding, so
// under any affine motion of the tets it moves by the same map.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>

#include "quilt/components/render_surface.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

// An axis-aligned box [0, a] × [0, b] × [0, c] as an OBJ with outward quads.
void write_box_obj(const std::string& path, double a, double b, double c) {
  std::ofstream f(path);
  for (int k = 0; k < 8; ++k) f << "v " << (k & 1 ? a : 0) << ' ' << (k & 2 ? b : 0) << ' ' << (k & 4 ? c : 0) << '\n';
  f << "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";
}

double volume(const TetMesh& m) {
  double v = 0;
  for (const auto& t : m.tets) {
    const Vec3 a = m.rest_positions.col(t[0]);
    v += (m.rest_positions.col(t[1]) - a).dot((m.rest_positions.col(t[2]) - a).cross(m.rest_positions.col(t[3]) - a)) / 6.0;
  }
  return v;
}

std::unique_ptr<World> load(const std::string& scene_path, Warnings& warnings) {
  auto w = World::load(scene_path, {}, warnings);
  EXPECT_TRUE(w.ok()) << (w.ok() ? "" : w.error().to_string());
  return w.ok() ? std::move(w.value()) : nullptr;
}

TEST(WorldSurface, SurfaceOnlyBodyIsTetrahedralizedAndCached) {
  if (std::system("command -v tetgen >/dev/null 2>&1") != 0) GTEST_SKIP() << "tetgen not installed";
  const std::string dir = test::scratch_dir("world_surface/tetgen");
  fs::remove_all(fs::path(dir) / "bakes");
  write_box_obj(dir + "/block.obj", 0.5, 0.25, 0.125);  // float-exact: assimp reads floats
  std::ofstream(dir + "/scene.toml") << "[[body]]\nname = \"block\"\nmesh = \"block.obj\"\n"
                                        "[body.tetrahedralize]\nmax_volume = 1e-4\n"
                                        "[body.initial]\ntranslation = [1, 0, 0]\n";
  Warnings warnings;
  auto w = load(dir + "/scene.toml", warnings);
  ASSERT_TRUE(w);
  EXPECT_TRUE(warnings.empty()) << warnings.front();
  const TetMesh& m = w->registry().get<TetMesh>(w->entity(0));
  EXPECT_NEAR(volume(m), 0.5 * 0.25 * 0.125, 1e-15);  // the enclosed volume, exactly
  EXPECT_GE(m.tet_count(), 157);                     // max_volume 1e-4 of 0.0156 m³
  EXPECT_NEAR(m.rest_positions.row(0).minCoeff(), 1.0, 1e-12);  // placed after tetgen
  ASSERT_TRUE(fs::exists(fs::path(dir) / "bakes" / "tetgen"));
  int cached = 0;
  for (const auto& e : fs::directory_iterator(fs::path(dir) / "bakes" / "tetgen")) cached += e.path().extension() == ".msh";
  EXPECT_EQ(cached, 1);
  // The second load reads the cache: same mesh.
  Warnings again;
  auto w2 = load(dir + "/scene.toml", again);
  ASSERT_TRUE(w2);
  const TetMesh& m2 = w2->registry().get<TetMesh>(w2->entity(0));
  EXPECT_EQ(m2.tets, m.tets);
  EXPECT_EQ((m2.rest_positions - m.rest_positions).norm(), 0.0);
}

TEST(WorldSurface, EmbeddedSurfaceFollowsAnAffineMotionOfTheTets) {
  const std::string dir = test::scratch_dir("world_surface/embed");
  // A render surface slightly larger than the tet box (so some vertices lie outside it and
  // follow their nearest tet by extrapolation), placed with the same [body.initial].
  std::ofstream f(dir + "/skin.obj");
  const double lo = -0.002, hx = 0.402, hy = 0.102, hz = 0.102;
  int id = 0;
  for (int i = 0; i <= 8; ++i)
    for (int j = 0; j <= 2; ++j) {
      f << "v " << lo + (hx - lo) * i / 8.0 << ' ' << lo + (hy - lo) * j / 2.0 << ' ' << hz << '\n';
      ++id;
    }
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 2; ++j) {
      const int a = 1 + i * 3 + j, b = a + 3;
      f << "f " << a << ' ' << b << ' ' << b + 1 << '\n' << "f " << a << ' ' << b + 1 << ' ' << a + 1 << '\n';
    }
  f.close();
  std::ofstream(dir + "/scene.toml") << "[simulation]\ngravity = [0, 0, 0]\n"
                                        "[[body]]\nname = \"bar\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [4, 1, 1] }\n"
                                        "surface = \"skin.obj\"\nmodes = 4\n"
                                        // planes are in world coordinates, after [body.initial]
                                        "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.67]]\n"
                                        "[body.initial]\nrotation_deg = [0, 0, 30]\ntranslation = [0.5, 0, 0]\n";
  Warnings warnings;
  auto w = load(dir + "/scene.toml", warnings);
  ASSERT_TRUE(w);
  const RenderSurface& surf = w->surface(0);
  ASSERT_TRUE(surf.embedding);
  EXPECT_EQ(surf.point_count, 27);
  EXPECT_EQ(surf.triangles.size(), 32u);
  ASSERT_EQ(surf.vertex_domain.size(), 27u);
  ASSERT_FALSE(warnings.empty());  // the overhanging vertices are reported
  EXPECT_NE(warnings.back().find("outside the tet mesh"), std::string::npos) << warnings.back();
  // Rest: the skin sits where the scene placed it.
  const Eigen::Affine3d place = Eigen::Translation3d(0.5, 0, 0) * Eigen::AngleAxisd(30 * EIGEN_PI / 180, Vec3::UnitZ());
  Mat3X rest;
  w->surface_positions(0, rest);
  Mat3X skin(3, 27);
  for (int i = 0, k = 0; i <= 8; ++i)
    for (int j = 0; j <= 2; ++j, ++k) skin.col(k) = place * Vec3(lo + (hx - lo) * i / 8.0, lo + (hy - lo) * j / 2.0, hz);
  // (assimp numbers OBJ vertices by first use and reads floats: match each to its nearest.)
  for (int i = 0; i < rest.cols(); ++i)
    EXPECT_LT((skin.colwise() - rest.col(i)).colwise().norm().minCoeff(), 1e-6) << "surface vertex " << i;
  // Move the tets by a rigid motion (which the domains represent exactly): the skin, including
  // its overhang, follows by the same motion.
  const Eigen::Affine3d move = Eigen::Translation3d(0.1, -0.2, 0.3) * Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized());
  const Mat3X x0 = w->positions(0);
  Mat3X x1 = move * x0;
  const VecX x = Eigen::Map<const VecX>(x1.data(), x1.size());
  ASSERT_TRUE(w->set_state(0, x, VecX::Zero(x.size())));
  Mat3X moved;
  w->surface_positions(0, moved);
  EXPECT_LT((moved - move * rest).cwiseAbs().maxCoeff(), 1e-12);
}

}  // namespace
}  // namespace quilt
