// The boundary surface of a tet mesh: the triangles used by exactly one tet, wound so that
// their normals point out of the body (what the renderer draws; computed once per mesh).
#pragma once
#include <array>
#include <vector>

#include "quilt/components/tet_mesh.hpp"

namespace quilt {

/// Faces used by exactly one tet of `mesh`, as vertex indices wound counter-clockwise seen
/// from outside ((b−a)×(c−a) points outward for a positively oriented tet). Faces shared by
/// two tets are interior and dropped; a face used by three or more tets (a non-manifold mesh)
/// is dropped too. Order: by tet, then by the tet's local face, so it is deterministic.
/// `owner_tet`, when given, receives the tet of each face.
std::vector<std::array<int, 3>> compute_boundary_faces(const TetMesh& mesh, std::vector<int>* owner_tet = nullptr);

}  // namespace quilt
