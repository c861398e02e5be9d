#include "tests/support/test_meshes.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "quilt/engine/fem/boundary_faces.hpp"
#include "quilt/engine/io/tetrahedralize.hpp"

namespace quilt::test {

std::optional<std::string> shared_mesh_path(const std::string& rel) {
  namespace fs = std::filesystem;
  const char* env = std::getenv("QUILT_SHARED_DIR");
  fs::path base = env ? fs::path(env) : fs::path(QUILT_SOURCE_DIR) / ".." / "shared";
  fs::path p = base / "data" / "meshes" / rel;
  if (fs::exists(p)) return p.string();
  return std::nullopt;
}

std::shared_ptr<const TetMesh> unstructured_bar(double max_volume, const std::string& scratch) {
  const TetMesh box = make_box_tet_mesh(Vec3(1.0, 0.1, 0.1), 10, 1, 1);
  SurfaceMesh s;
  s.positions = box.rest_positions;
  s.triangles = compute_boundary_faces(box);
  s.source = "bar surface";
  TetrahedralizeSettings t;
  t.max_volume = max_volume;
  Warnings w;
  auto r = tetrahedralize_surface(s, t, scratch_dir(scratch), w);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? std::make_shared<const TetMesh>(std::move(r.value())) : nullptr;
}

std::string scratch_dir(const std::string& name) {
  namespace fs = std::filesystem;
  const char* env = std::getenv("QUILT_BINARY_DIR");
  fs::path base = env ? fs::path(env) : fs::temp_directory_path();
  fs::path p = base / "test_scratch" / name;
  fs::create_directories(p);
  return p.string();
}

}  // namespace quilt::test
