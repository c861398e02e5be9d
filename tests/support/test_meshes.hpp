// Small generated meshes shared by tests and benchmarks, and the path to ../shared/data.
#pragma once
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

/// A directory for test outputs under the build tree (created).
std::string scratch_dir(const std::string& name);

}  // namespace quilt::test
