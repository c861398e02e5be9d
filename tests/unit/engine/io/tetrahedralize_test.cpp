// Tests for surface → tet mesh through TetGen (engine/io/tetrahedralize). The check that does
// not trust TetGen is volume: the tets must fill exactly what the surface encloses (divergence
// theorem), which fails for lost, overlapping or outside tets. Skipped where tetgen is absent.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "quilt/engine/io/mesh_check.hpp"
#include "quilt/engine/io/tetrahedralize.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

bool tetgen_installed() {
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "/usr/bin:/bin");
  for (std::string dir; std::getline(dirs, dir, ':');)
    if (!dir.empty() && ::access((fs::path(dir) / "tetgen").c_str(), X_OK) == 0) return true;
  return false;
}

#define REQUIRE_TETGEN() \
  if (!tetgen_installed()) GTEST_SKIP() << "tetgen not installed (Debian: apt-get install tetgen)"

/// An empty cache folder of its own per test (CTest runs tests as parallel processes).
std::string fresh_dir(const std::string& name) {
  const fs::path p = fs::path(test::scratch_dir("tetrahedralize")) / name;
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

double enclosed_volume(const SurfaceMesh& s) {
  double v = 0;
  for (const auto& t : s.triangles)
    v += s.positions.col(t[0]).dot(s.positions.col(t[1]).cross(s.positions.col(t[2])));
  return v / 6.0;
}

std::string join(const Warnings& w) {
  std::string s;
  for (const auto& x : w) s += x + "\n";
  return s;
}

/// Box [0,size]³ shifted by `offset`, 12 outward triangles.
SurfaceMesh cube(double size = 1.0, const Vec3& offset = Vec3::Zero()) {
  SurfaceMesh s;
  s.source = "cube.obj";
  s.positions.resize(3, 8);
  for (int i = 0; i < 8; ++i)
    s.positions.col(i) =
        offset + size * Vec3((i == 1 || i == 2 || i == 5 || i == 6) ? 1 : 0,
                             (i == 2 || i == 3 || i == 6 || i == 7) ? 1 : 0, i >= 4 ? 1 : 0);
  s.triangles = {{0, 3, 2}, {0, 2, 1}, {4, 5, 6}, {4, 6, 7}, {0, 1, 5}, {0, 5, 4},
                 {1, 2, 6}, {1, 6, 5}, {2, 3, 7}, {2, 7, 6}, {3, 0, 4}, {3, 4, 7}};
  return s;
}

/// Icosahedron subdivided `levels` times, vertices pushed onto the unit sphere: a curved
/// closed surface (162 vertices, 320 triangles at 2 levels).
SurfaceMesh icosphere(int levels) {
  const double g = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<Vec3> v = {{-1, g, 0},  {1, g, 0},  {-1, -g, 0}, {1, -g, 0}, {0, -1, g},  {0, 1, g},
                         {0, -1, -g}, {0, 1, -g}, {g, 0, -1},  {g, 0, 1},  {-g, 0, -1}, {-g, 0, 1}};
  std::vector<std::array<int, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                       {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                       {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                       {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int l = 0; l < levels; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[static_cast<size_t>(a)] + v[static_cast<size_t>(b)]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<std::array<int, 3>> next;
    for (const auto& t : f) {
      const int a = midpoint(t[0], t[1]), b = midpoint(t[1], t[2]), c = midpoint(t[2], t[0]);
      next.insert(next.end(), {{t[0], a, c}, {t[1], b, a}, {t[2], c, b}, {a, b, c}});
    }
    f = std::move(next);
  }
  SurfaceMesh s;
  s.source = "icosphere.off";
  s.positions.resize(3, static_cast<Eigen::Index>(v.size()));
  for (size_t i = 0; i < v.size(); ++i) s.positions.col(static_cast<Eigen::Index>(i)) = v[i];
  s.triangles = f;
  return s;
}

TetMesh expect_tets(const SurfaceMesh& s, const TetrahedralizeSettings& settings,
                    const std::string& cache, Warnings& w, bool* hit = nullptr) {
  auto r = tetrahedralize_surface(s, settings, cache, w, hit);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? std::move(r).value() : TetMesh{};
}

/// The tets fill the surface's volume exactly, all positively oriented.
void expect_fills(const TetMesh& m, const SurfaceMesh& s) {
  ASSERT_GT(m.tet_count(), 0);
  const MeshStats st = compute_mesh_stats(m);
  const double v = enclosed_volume(s);
  EXPECT_NEAR(st.total_volume, v, 1e-9 * v);
  EXPECT_GT(st.min_volume, 0.0);
  EXPECT_EQ(st.components, 1);
  EXPECT_EQ(st.unreferenced, 0);
  EXPECT_EQ(m.source, s.source);
}

TEST(Tetrahedralize, ClosedCubeIsFilledExactly) {
  REQUIRE_TETGEN();
  const SurfaceMesh s = cube(2.0, Vec3(-1, 0.5, 3));
  Warnings w;
  bool hit = true;
  const TetMesh m = expect_tets(s, {}, "", w, &hit);
  expect_fills(m, s);
  EXPECT_FALSE(hit);
  EXPECT_TRUE(w.empty()) << join(w);
}

TEST(Tetrahedralize, IcosphereIsFilledExactly) {
  REQUIRE_TETGEN();
  const SurfaceMesh s = icosphere(2);
  ASSERT_EQ(s.triangle_count(), 320);
  Warnings w;
  const TetMesh m = expect_tets(s, {}, "", w);
  expect_fills(m, s);
  EXPECT_TRUE(w.empty()) << join(w);
}

TEST(Tetrahedralize, SecondCallHitsTheCacheWithTheIdenticalMesh) {
  REQUIRE_TETGEN();
  const std::string cache = fresh_dir("hit");
  const SurfaceMesh s = icosphere(1);
  TetrahedralizeSettings settings;
  settings.min_dihedral_deg = 10;
  Warnings w;
  bool hit = true;
  const TetMesh first = expect_tets(s, settings, cache, w, &hit);
  EXPECT_FALSE(hit);
  int files = 0;
  for (const auto& e : fs::directory_iterator(cache)) {
    ++files;
    const std::string name = e.path().filename().string();
    EXPECT_EQ(name.size(), 16 + std::string(".tet.msh").size()) << name;
    EXPECT_TRUE(name.ends_with(".tet.msh")) << name;
  }
  EXPECT_EQ(files, 1);

  const TetMesh second = expect_tets(s, settings, cache, w, &hit);
  EXPECT_TRUE(hit);
  EXPECT_EQ(second.rest_positions, first.rest_positions);  // exact: shortest round-trip text
  EXPECT_EQ(second.tets, first.tets);
  EXPECT_EQ(second.source, s.source);
  EXPECT_TRUE(w.empty()) << join(w);

  // Any setting that changes the mesh changes the key.
  settings.max_volume = 0.01;
  expect_tets(s, settings, cache, w, &hit);
  EXPECT_FALSE(hit);
}

TEST(Tetrahedralize, CorruptCacheFileIsRebuiltWithAWarning) {
  REQUIRE_TETGEN();
  const std::string cache = fresh_dir("corrupt");
  const SurfaceMesh s = cube();
  Warnings w;
  bool hit = false;
  const TetMesh first = expect_tets(s, {}, cache, w, &hit);
  const fs::path file = fs::directory_iterator(cache)->path();
  std::ofstream(file, std::ios::trunc) << "$MeshFormat\n4.1 0 8\n$EndMeshFormat\n$Nodes\n1 2";
  const TetMesh again = expect_tets(s, {}, cache, w, &hit);
  EXPECT_FALSE(hit);
  ASSERT_EQ(w.size(), 1u) << join(w);
  EXPECT_NE(w[0].find("unreadable cache file"), std::string::npos) << w[0];
  EXPECT_EQ(again.tets, first.tets);
  expect_tets(s, {}, cache, w, &hit);  // rewritten
  EXPECT_TRUE(hit);
}

TEST(Tetrahedralize, MaxVolumeMakesMoreAndSmallerTets) {
  REQUIRE_TETGEN();
  const SurfaceMesh s = cube();
  Warnings w;
  const TetMesh coarse = expect_tets(s, {}, "", w);
  TetrahedralizeSettings fine_settings;
  fine_settings.max_volume = 0.005;
  const TetMesh fine = expect_tets(s, fine_settings, "", w);
  expect_fills(fine, s);
  EXPECT_GT(fine.tet_count(), 4 * coarse.tet_count());
  EXPECT_GE(fine.tet_count(), 200);  // at least volume / max_volume
  double largest = 0;
  for (int t = 0; t < fine.tet_count(); ++t) {
    const auto& v = fine.tets[static_cast<size_t>(t)];
    const Vec3 a = fine.rest_positions.col(v[0]);
    largest = std::max(
        largest,
        (fine.rest_positions.col(v[1]) - a)
                .dot((fine.rest_positions.col(v[2]) - a).cross(fine.rest_positions.col(v[3]) - a)) /
            6.0);
  }
  EXPECT_LE(largest, 0.005 * (1 + 1e-9));
  EXPECT_TRUE(w.empty()) << join(w);
}

TEST(Tetrahedralize, PreserveSurfaceKeepsTheSurfaceTriangles) {
  // With -Y TetGen adds no points on the surface, so the mesh's boundary is the input's 320
  // triangles even under a volume bound that refines the inside.
  REQUIRE_TETGEN();
  const SurfaceMesh s = icosphere(2);
  TetrahedralizeSettings settings;
  settings.preserve_surface = true;
  settings.max_volume = 0.01;
  Warnings w;
  const TetMesh m = expect_tets(s, settings, "", w);
  expect_fills(m, s);
  EXPECT_EQ(compute_mesh_stats(m).boundary_faces, 320);
  EXPECT_EQ(m.rest_positions.leftCols(s.vertex_count()), s.positions);  // inputs kept, first
}

// ---- errors ------------------------------------------------------------------------------

void expect_error(const Result<TetMesh>& r, const std::string& source,
                  const std::vector<std::string>& parts) {
  ASSERT_FALSE(r.ok()) << "tetrahedralized but should not";
  const std::string s = r.error().to_string();
  EXPECT_EQ(r.error().file, source) << s;
  for (const auto& p : parts)
    EXPECT_NE(s.find(p), std::string::npos) << "no '" << p << "' in " << s;
}

TEST(TetrahedralizeErrors, OpenSurfaceIsRejected) {
  // A cube with its top face removed encloses nothing (TetGen itself would write no tets).
  SurfaceMesh s = cube();
  s.source = "open_cube.obj";
  s.triangles.erase(s.triangles.begin() + 2, s.triangles.begin() + 4);
  Warnings w;
  expect_error(tetrahedralize_surface(s, {}, "", w), "open_cube.obj",
               {"not closed", "4 edges belong to only one triangle"});
}

TEST(TetrahedralizeErrors, SelfIntersectingSurfaceNamesTheSourceAndTetgensFindings) {
  // Two overlapping closed cubes: closed, so only TetGen can find the problem.
  REQUIRE_TETGEN();
  SurfaceMesh s = cube();
  const SurfaceMesh other = cube(1.0, Vec3(0.5, 0.3, 0.2));
  s.source = "overlapping_cubes.obj";
  s.positions.conservativeResize(3, 16);
  s.positions.rightCols(8) = other.positions;
  for (auto t : other.triangles) s.triangles.push_back({t[0] + 8, t[1] + 8, t[2] + 8});
  Warnings w;
  expect_error(tetrahedralize_surface(s, {}, "", w), "overlapping_cubes.obj",
               {"tetgen could not tetrahedralize the surface", "tetgen log", "intersect"});
}

TEST(TetrahedralizeErrors, MissingProgramSaysHowToInstallIt) {
  TetrahedralizeSettings settings;
  settings.program = "quilt-test-no-such-tetgen";
  Warnings w;
  expect_error(tetrahedralize_surface(cube(), settings, "", w), "cube.obj",
               {"not found", "apt-get install tetgen"});
}

TEST(TetrahedralizeErrors, BadSettingsAndIndicesAreErrors) {
  Warnings w;
  TetrahedralizeSettings q;
  q.max_radius_edge = 0.9;
  expect_error(tetrahedralize_surface(cube(), q, "", w), "cube.obj", {"max_radius_edge"});
  TetrahedralizeSettings a;
  a.min_dihedral_deg = 80;
  expect_error(tetrahedralize_surface(cube(), a, "", w), "cube.obj", {"min_dihedral_deg"});
  TetrahedralizeSettings v;
  v.max_volume = -1;
  expect_error(tetrahedralize_surface(cube(), v, "", w), "cube.obj", {"max_volume"});
  TetrahedralizeSettings tiny;
  tiny.max_volume = 1e-12;  // 10¹² tets for a 1 m cube: refused before running anything
  expect_error(tetrahedralize_surface(cube(), tiny, "", w), "cube.obj", {"would make about"});
  SurfaceMesh bad = cube();
  bad.triangles[3][1] = 8;
  expect_error(tetrahedralize_surface(bad, {}, "", w), "cube.obj", {"out of range"});
  SurfaceMesh nan = cube();
  nan.positions(1, 4) = std::nan("");
  expect_error(tetrahedralize_surface(nan, {}, "", w), "cube.obj", {"not finite"});
}

TEST(Tetrahedralize, TemporaryFilesAreRemoved) {
  // TMPDIR pointed at a private folder, so other processes' files cannot confuse the count.
  REQUIRE_TETGEN();
  const std::string tmp = fresh_dir("tmpdir");
  const char* old = std::getenv("TMPDIR");
  const std::string saved = old ? old : "";
  ::setenv("TMPDIR", tmp.c_str(), 1);
  Warnings w;
  (void)tetrahedralize_surface(cube(), {}, "", w);  // success
  SurfaceMesh s = cube();
  const SurfaceMesh other = cube(1.0, Vec3(0.5, 0.3, 0.2));
  s.positions.conservativeResize(3, 16);
  s.positions.rightCols(8) = other.positions;
  for (auto t : other.triangles) s.triangles.push_back({t[0] + 8, t[1] + 8, t[2] + 8});
  (void)tetrahedralize_surface(s, {}, "", w);  // tetgen failure
  if (old)
    ::setenv("TMPDIR", saved.c_str(), 1);
  else
    ::unsetenv("TMPDIR");
  EXPECT_TRUE(fs::is_empty(tmp));
}

}  // namespace
}  // namespace quilt
