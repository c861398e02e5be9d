// Bake stage for method springs (the Kim & James 2011 baseline): the vertex partition made
// element-based. Each coupling element joins the domain that owns most of its vertices (ties:
// the lowest domain id); a vertex used by the elements of several domains is copied into each;
// every pair of copies of one vertex is joined by a zero-length spring.
#pragma once
#include <array>
#include <vector>

#include "quilt/components/partition.hpp"
#include "quilt/components/tet_mesh.hpp"

namespace quilt {

struct SpringSplit {
  TetMesh mesh;                           ///< every domain's own copy of its vertices
  std::vector<int> label;                 ///< (split vertices) domain id
  std::vector<int> body_vertex;           ///< split vertex → original vertex
  std::vector<int> primary;               ///< original vertex → the copy that represents it
  std::vector<std::array<int, 2>> springs;  ///< split vertex pairs, each a copy of one vertex
};

/// Precondition: every vertex has a domain in `domain_of_vertex`.
SpringSplit make_spring_split(const TetMesh& mesh, const std::vector<int>& domain_of_vertex);

}  // namespace quilt
