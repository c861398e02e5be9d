// RenderSurface: the triangles a renderer draws for a body and where their vertices come from,
// so a game reads back only those each frame. Either the tet mesh's boundary faces (each
// surface vertex is a body vertex), or a detailed triangle mesh embedded in the tets (each
// surface vertex is a fixed barycentric combination of one tet's vertices).
#pragma once
#include <array>
#include <memory>
#include <vector>

namespace quilt {

struct SurfaceEmbedding;

struct RenderSurface {
  std::vector<std::array<int, 3>> triangles;  ///< indices into the surface vertices, outward winding
  /// Boundary surface: the body vertex of each surface vertex, ascending. Embedded surface:
  /// the body vertices the embedding reads, ascending (what must be reconstructed).
  std::vector<int> vertices;
  std::shared_ptr<const SurfaceEmbedding> embedding;  ///< set for an embedded surface
  int point_count = 0;                  ///< surface vertices (== vertices.size() unless embedded)
  std::vector<int> vertex_domain;       ///< per surface vertex: its domain; empty for full space
  std::vector<char> coupling_triangle;  ///< per triangle: 1 on a coupling element; empty for full space
};

}  // namespace quilt
