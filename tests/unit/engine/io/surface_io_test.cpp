// Tests for surface loading and saving (engine/io/surface_io): one small cube per format, checked
// by counts and by the volume it encloses (which catches lost, duplicated or flipped triangles
// that counts alone would miss), plus the error paths and the shared octopus surface.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/io/surface_io.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = (fs::path(test::scratch_dir("surface_io")) / name).string();
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

/// Divergence theorem: positive for a closed surface wound outward.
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

SurfaceMesh expect_load(const std::string& path, Warnings& w) {
  auto r = load_surface_mesh(path, w);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? std::move(r).value() : SurfaceMesh{};
}

/// A closed 2 m cube [0,2]³ (volume 8): 8 vertices and 12 triangles whatever the format.
void expect_cube(const SurfaceMesh& s, const std::string& path) {
  EXPECT_EQ(s.vertex_count(), 8) << path;
  EXPECT_EQ(s.triangle_count(), 12) << path;
  EXPECT_NEAR(enclosed_volume(s), 8.0, 1e-12) << path;
  EXPECT_EQ(s.source, path);
}

// Quads, as exporters usually write cubes: loading must triangulate them.
const char* kCubeObj =
    "# cube\n"
    "v 0 0 0\nv 2 0 0\nv 2 2 0\nv 0 2 0\nv 0 0 2\nv 2 0 2\nv 2 2 2\nv 0 2 2\n"
    "vn 0 0 -1\n"
    "f 1//1 4//1 3//1 2//1\n"
    "f 5 6 7 8\n"
    "f 1 2 6 5\n"
    "f 2 3 7 6\n"
    "f 3 4 8 7\n"
    "f 4 1 5 8\n";

const char* kCubePly =
    "ply\nformat ascii 1.0\ncomment cube\nelement vertex 8\n"
    "property float x\nproperty float y\nproperty float z\n"
    "element face 6\nproperty list uchar int vertex_indices\nend_header\n"
    "0 0 0\n2 0 0\n2 2 0\n0 2 0\n0 0 2\n2 0 2\n2 2 2\n0 2 2\n"
    "4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n";

const char* kCubeOff =
    "OFF\n8 6 0\n"
    "0 0 0\n2 0 0\n2 2 0\n0 2 0\n0 0 2\n2 0 2\n2 2 2\n0 2 2\n"
    "4 0 3 2 1\n4 4 5 6 7\n4 0 1 5 4\n4 1 2 6 5\n4 2 3 7 6\n4 3 0 4 7\n";

/// ASCII STL of the cube: 12 facets with their own three corners each, so the 36 corners must
/// be welded back to 8 vertices.
std::string cube_stl() {
  const int q[6][4] = {{0, 3, 2, 1}, {4, 5, 6, 7}, {0, 1, 5, 4},
                       {1, 2, 6, 5}, {2, 3, 7, 6}, {3, 0, 4, 7}};
  const char* v[8] = {"0 0 0", "2 0 0", "2 2 0", "0 2 0", "0 0 2", "2 0 2", "2 2 2", "0 2 2"};
  std::string s = "solid cube\n";
  for (const auto& f : q)
    for (const auto& t :
         {std::array<int, 3>{f[0], f[1], f[2]}, std::array<int, 3>{f[0], f[2], f[3]}}) {
      s += " facet normal 0 0 0\n  outer loop\n";
      for (int i : t) s += std::string("   vertex ") + v[i] + "\n";
      s += "  endloop\n endfacet\n";
    }
  return s + "endsolid cube\n";
}

TEST(SurfaceIo, CubeInEveryTextFormat) {
  const std::vector<std::pair<std::string, std::string>> files = {{"cube.obj", kCubeObj},
                                                                  {"cube.ply", kCubePly},
                                                                  {"cube.off", kCubeOff},
                                                                  {"cube.stl", cube_stl()}};
  for (const auto& [name, text] : files) {
    const std::string path = write_file(name, text);
    Warnings w;
    expect_cube(expect_load(path, w), path);
    EXPECT_TRUE(w.empty()) << path << ": " << join(w);
  }
}

TEST(SurfaceIo, MeshesOfOneFileAreMergedAndWeldedWhereTheyTouch) {
  // Two boxes in separate OBJ objects sharing the face x = 2: the shared corners weld, so the
  // merged surface has 12 vertices, not 16, and still encloses both volumes.
  std::string obj = kCubeObj;
  obj +=
      "o second\nv 2 0 0\nv 4 0 0\nv 4 2 0\nv 2 2 0\nv 2 0 2\nv 4 0 2\nv 4 2 2\nv 2 2 2\n"
      "f 9 12 11 10\nf 13 14 15 16\nf 9 10 14 13\nf 10 11 15 14\nf 11 12 16 15\nf 12 9 13 16\n";
  const std::string path = write_file("two_boxes.obj", obj);
  Warnings w;
  const SurfaceMesh s = expect_load(path, w);
  EXPECT_EQ(s.vertex_count(), 12);
  EXPECT_EQ(s.triangle_count(), 24);
  EXPECT_NEAR(enclosed_volume(s), 16.0, 1e-12);
  EXPECT_TRUE(w.empty()) << join(w);
}

TEST(SurfaceIo, PointsAndLinesAreIgnoredWithAWarning) {
  std::string obj = kCubeObj;
  obj += "l 1 2\np 3\n";
  const std::string path = write_file("cube_lines.obj", obj);
  Warnings w;
  expect_cube(expect_load(path, w), path);
  ASSERT_EQ(w.size(), 1u) << join(w);
  EXPECT_NE(w[0].find(path), std::string::npos) << w[0];
  EXPECT_NE(w[0].find("lines"), std::string::npos) << w[0];
}

TEST(SurfaceIo, ZeroAreaTrianglesAreDroppedWithACount) {
  // A sliver along an existing edge (collinear corners) and a triangle with a repeated corner.
  std::string obj = kCubeObj;
  obj += "v 1 0 0\nf 1 9 2\nf 1 1 2\n";
  const std::string path = write_file("cube_degenerate.obj", obj);
  Warnings w;
  expect_cube(expect_load(path, w), path);  // vertex 9 is then unused and dropped too
  ASSERT_EQ(w.size(), 1u) << join(w);
  EXPECT_NE(w[0].find("dropped 2 zero-area triangles"), std::string::npos) << w[0];
}

// ---- node transforms (glTF) -------------------------------------------------------------

std::string base64(const std::vector<unsigned char>& in) {
  static const char* k = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (size_t i = 0; i < in.size(); i += 3) {
    const unsigned n = (in[i] << 16u) | ((i + 1 < in.size() ? in[i + 1] : 0u) << 8u) |
                       (i + 2 < in.size() ? in[i + 2] : 0u);
    out += k[(n >> 18) & 63];
    out += k[(n >> 12) & 63];
    out += i + 1 < in.size() ? k[(n >> 6) & 63] : '=';
    out += i + 2 < in.size() ? k[n & 63] : '=';
  }
  return out;
}

TEST(SurfaceIo, GltfNodeTransformsPlaceEachInstance) {
  // One unit-cube mesh used by two nodes: one translated by (10,0,0), one mirrored in x and
  // scaled by 2 (volume 8). The mirror must not turn the second instance inside out.
  const float p[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                         {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}};
  const std::uint16_t idx[36] = {0, 3, 2, 0, 2, 1, 4, 5, 6, 4, 6, 7, 0, 1, 5, 0, 5, 4,
                                 1, 2, 6, 1, 6, 5, 2, 3, 7, 2, 7, 6, 3, 0, 4, 3, 4, 7};
  std::vector<unsigned char> buf(sizeof p + sizeof idx);
  std::memcpy(buf.data(), p, sizeof p);
  std::memcpy(buf.data() + sizeof p, idx, sizeof idx);
  const std::string gltf =
      R"({"asset":{"version":"2.0"},"scene":0,"scenes":[{"nodes":[0,1]}],)"
      R"("nodes":[{"mesh":0,"translation":[10,0,0]},{"mesh":0,"scale":[-2,2,2]}],)"
      R"("meshes":[{"primitives":[{"attributes":{"POSITION":0},"indices":1,"mode":4}]}],)"
      R"("accessors":[{"bufferView":0,"componentType":5126,"count":8,"type":"VEC3",)"
      R"("min":[0,0,0],"max":[1,1,1]},)"
      R"({"bufferView":1,"componentType":5123,"count":36,"type":"SCALAR"}],)"
      R"("bufferViews":[{"buffer":0,"byteOffset":0,"byteLength":96},)"
      R"({"buffer":0,"byteOffset":96,"byteLength":72}],)"
      R"("buffers":[{"byteLength":168,"uri":"data:application/octet-stream;base64,)" +
      base64(buf) + R"("}]})";
  const std::string path = write_file("two_instances.gltf", gltf);
  Warnings w;
  const SurfaceMesh s = expect_load(path, w);
  EXPECT_EQ(s.vertex_count(), 16);
  EXPECT_EQ(s.triangle_count(), 24);
  EXPECT_NEAR(enclosed_volume(s), 1.0 + 8.0, 1e-12);
  EXPECT_DOUBLE_EQ(s.positions.row(0).maxCoeff(), 11.0);
  EXPECT_DOUBLE_EQ(s.positions.row(0).minCoeff(), -2.0);
  EXPECT_TRUE(w.empty()) << join(w);
}

// ---- saving ------------------------------------------------------------------------------

TEST(SurfaceIo, SaveObjRoundTrips) {
  // Coordinates that are not floats: assimp loads float positions, so the round trip is exact
  // only to float precision. assimp's OBJ reader numbers vertices by first use, so the check
  // is triangle by triangle, corner by corner, by position.
  Warnings w;
  SurfaceMesh s = expect_load(write_file("rt_in.ply", kCubePly), w);
  s.positions *= 0.1;
  const std::string out = (fs::path(test::scratch_dir("surface_io")) / "sub" / "rt.obj").string();
  fs::remove(out);
  ASSERT_TRUE(save_surface_obj(s, out).ok());
  EXPECT_FALSE(fs::exists(temporary_path_for(out)));
  const SurfaceMesh back = expect_load(out, w);
  ASSERT_EQ(back.vertex_count(), s.vertex_count());
  ASSERT_EQ(back.triangle_count(), s.triangle_count());
  for (size_t f = 0; f < s.triangles.size(); ++f)
    for (size_t k = 0; k < 3; ++k)
      EXPECT_LT(
          (back.positions.col(back.triangles[f][k]) - s.positions.col(s.triangles[f][k])).norm(),
          1e-7)
          << "triangle " << f << " corner " << k;
  EXPECT_NEAR(enclosed_volume(back), 0.008, 1e-8);
  EXPECT_TRUE(w.empty()) << join(w);
}

TEST(SurfaceIo, SaveRejectsABadIndexAndWritesNothing) {
  SurfaceMesh s;
  s.positions = Mat3X::Zero(3, 3);
  s.triangles = {{0, 1, 3}};
  const std::string out = (fs::path(test::scratch_dir("surface_io")) / "bad_index.obj").string();
  fs::remove(out);
  const Status st = save_surface_obj(s, out);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.error().to_string().find("out of range"), std::string::npos);
  EXPECT_FALSE(fs::exists(out));
}

// ---- bad input ---------------------------------------------------------------------------

void expect_error(const std::string& path, const std::string& complaint) {
  Warnings w;
  auto r = load_surface_mesh(path, w);
  ASSERT_FALSE(r.ok()) << path << " loaded but should not";
  const std::string s = r.error().to_string();
  EXPECT_EQ(r.error().file, path) << s;
  EXPECT_NE(s.find(complaint), std::string::npos) << s;
}

TEST(SurfaceIoErrors, MissingFileNamesThePath) {
  expect_error((fs::path(test::scratch_dir("surface_io")) / "no_such_mesh.obj").string(),
               "cannot open");
}

TEST(SurfaceIoErrors, BinaryGarbageIsAnAssimpError) {
  std::string junk;
  for (int i = 0; i < 4096; ++i) junk += static_cast<char>((i * 7919 + 13) & 0xff);
  expect_error(write_file("garbage.ply", junk), "assimp could not read the file");
  expect_error(write_file("garbage.xyz123", junk), "assimp could not read the file");
}

TEST(SurfaceIoErrors, TextWithoutFacesHasNoTriangles) {
  // Either assimp rejects it or it parses to nothing; both must be errors naming the file.
  Warnings w;
  const std::string path = write_file("garbage.obj", "hello world\nthis is not a mesh\n");
  auto r = load_surface_mesh(path, w);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.error().file, path);
}

TEST(SurfaceIoErrors, OnlyDegenerateTrianglesIsAnError) {
  expect_error(write_file("flat.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"),
               "no triangles (all 1 have zero area)");
}

TEST(SurfaceIoErrors, PointsOnlyIsAnError) {
  expect_error(write_file("points.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\np 1\np 2\n"), "no triangles");
}

// ---- shared data -------------------------------------------------------------------------

TEST(SurfaceIoShared, OctopusOffSurface) {
  // The surface TetGen made octopus_softcon_83k from: checks assimp's OFF reader on a real
  // file (closed, outward wound, every vertex used).
  const auto path = test::shared_mesh_path("octopus_softcon_83k/octopus_softcon_surface.off");
  if (!path) GTEST_SKIP() << "octopus_softcon_83k/octopus_softcon_surface.off not found";
  Warnings w;
  const SurfaceMesh s = expect_load(*path, w);
  EXPECT_EQ(s.vertex_count(), 881);
  EXPECT_EQ(s.triangle_count(), 1758);
  EXPECT_GT(enclosed_volume(s), 0.0);
  EXPECT_TRUE(w.empty()) << join(w);
  // Euler characteristic of a closed genus-0 surface: V − E + F = 2 with E = 3F/2.
  EXPECT_EQ(s.vertex_count() - 3 * s.triangle_count() / 2 + s.triangle_count(), 2);
}

}  // namespace
}  // namespace quilt
