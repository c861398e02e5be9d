// RenderSurface: the triangles a renderer draws for a body (its tet mesh's boundary faces, for
// now) and the vertices they use, so a game reads back only those vertices each frame.
#pragma once
#include <array>
#include <vector>

namespace quilt {

struct RenderSurface {
  std::vector<std::array<int, 3>> triangles;  ///< indices into `vertices`, outward winding
  std::vector<int> vertices;                  ///< body vertex ids used by the triangles, ascending
};

}  // namespace quilt
