// SurfaceMesh: a triangle surface (a detailed render mesh, or the boundary a tet mesh is made
// from). Plain data; loading and saving live in engine/io/surface_io.
#pragma once
#include <array>
#include <string>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct SurfaceMesh {
  Mat3X positions;                            ///< (3 × n) vertex positions, metres
  std::vector<std::array<int, 3>> triangles;  ///< 0-based vertex indices, file's winding
  std::string source;                         ///< file it came from (for messages), may be empty

  int vertex_count() const { return static_cast<int>(positions.cols()); }
  int triangle_count() const { return static_cast<int>(triangles.size()); }
};

}  // namespace quilt
