// Pins: Dirichlet-constrained vertices of a body, held at their target positions.
#pragma once
#include <vector>

#include "engine/math/types.hpp"

namespace quilt {

struct Pins {
  std::vector<int> vertices;      ///< sorted, unique
  std::vector<char> is_pinned;    ///< (n) 1 where pinned
  Mat3X targets;                  ///< (3 × vertices.size()) held positions, m

  bool empty() const { return vertices.empty(); }
};

}  // namespace quilt
