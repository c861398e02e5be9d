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
  /// Index in the source file of each vertex, when loading dropped some (unreferenced
  /// vertices); empty when the file's numbering is kept as it is.
  std::vector<int> source_vertex;
  int source_vertex_count = 0;          ///< the file's vertex count when source_vertex is set

  int vertex_count() const { return static_cast<int>(rest_positions.cols()); }
  int tet_count() const { return static_cast<int>(tets.size()); }
};

}  // namespace quilt
