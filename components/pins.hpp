// Pins: Dirichlet-constrained vertices of a body, held at their target positions.
#pragma once
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct Pins {
  std::vector<int> vertices;      ///< sorted, unique
  std::vector<char> is_pinned;    ///< (n) 1 where pinned
  Mat3X targets;                  ///< (3 × vertices.size()) held positions, m

  bool empty() const { return vertices.empty(); }
};

/// Pins holding the flagged vertices (one flag per vertex) at their rest positions.
inline Pins make_pins(const Mat3X& rest_positions, std::vector<char> is_pinned) {
  Pins p;
  p.is_pinned = std::move(is_pinned);
  for (int k = 0; k < static_cast<int>(p.is_pinned.size()); ++k)
    if (p.is_pinned[k]) p.vertices.push_back(k);
  p.targets.resize(3, static_cast<Eigen::Index>(p.vertices.size()));
  for (std::size_t i = 0; i < p.vertices.size(); ++i) p.targets.col(i) = rest_positions.col(p.vertices[i]);
  return p;
}

}  // namespace quilt
