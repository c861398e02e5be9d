// Structured box tet meshes (6 tets per cell, conforming Kuhn split), for tests, benchmarks
// and scenes that ask for a generated box instead of a mesh file.
#pragma once
#include "quilt/components/tet_mesh.hpp"

namespace quilt {

/// Box [0,size.x]×[0,size.y]×[0,size.z] with nx×ny×nz cells, 6·nx·ny·nz positively
/// oriented tets (Kuhn split, mirrored in odd cells so the mesh is reflection-symmetric).
/// Vertex (i,j,k) has index (i*(ny+1)+j)*(nz+1)+k.
TetMesh make_box_tet_mesh(const Vec3& size, int nx, int ny, int nz);

}  // namespace quilt
