// TetMesh: rest geometry of a tetrahedral body (cold data, immutable after loading).
#pragma once
#include <array>
#include <string>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct TetMesh {
  Mat3X rest_positions;                 ///< (3 × n) rest vertex positions, metres
  std::vector<std::array<int, 4>> tets; ///< 0-based vertex indices, positively oriented
  std::string source;                   ///< file it came from (for messages), may be empty

  int vertex_count() const { return static_cast<int>(rest_positions.cols()); }
  int tet_count() const { return static_cast<int>(tets.size()); }
};

}  // namespace quilt
