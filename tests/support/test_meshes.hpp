// Small generated meshes shared by tests and benchmarks, and the path to ../shared/data.
#pragma once
#include <memory>
#include <optional>
#include <string>

#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/fem/box_mesh.hpp"

namespace quilt::test {

/// ../shared/data/meshes/<rel> if it exists (QUILT_SHARED_DIR overrides ../shared), else nullopt.
std::optional<std::string> shared_mesh_path(const std::string& rel);

/// Cantilever 1 × 0.1 × 0.1 m along x, cells per side as given.
inline TetMesh make_cantilever(int nx, int nyz) {
  return make_box_tet_mesh(Vec3(1.0, 0.1, 0.1), nx, nyz, nyz);
}

/// An unstructured 1 × 0.1 × 0.1 m bar along x, at the origin: TetGen on the box's surface with
/// tets of at most `max_volume` m³ (7e-6: ~3.5K tets; 3e-5: ~1K). Null after a test failure.
std::shared_ptr<const TetMesh> unstructured_bar(double max_volume, const std::string& scratch);

/// A directory for test outputs under the build tree (created).
std::string scratch_dir(const std::string& name);

}  // namespace quilt::test
