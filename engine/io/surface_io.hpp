// Triangle surface meshes through assimp (.obj .ply .stl .off .gltf/.glb .fbx .dae ...): the
// detailed surfaces a renderer draws over a coarse tet mesh, and the closed surfaces a tet mesh
// is generated from (engine/io/tetrahedralize).
#pragma once
#include <string>

#include "components/surface_mesh.hpp"
#include "engine/error.hpp"

namespace quilt {

/// Loads every triangle of the file's scene into one mesh: all meshes, each placed by its
/// node's transform (instanced meshes once per instance; mirrored nodes keep outward winding).
/// Vertices at exactly the same position are welded, across meshes too, so a surface split
/// into parts by material or normals comes back watertight; unreferenced vertices are dropped.
/// Warnings (prefixed with the path): points and lines ignored, zero-area triangles dropped
/// (area ≤ 1e-12 · bbox diagonal²). Errors name the file: cannot open, assimp could not read it
/// (with assimp's message), a non-finite coordinate, no triangles left.
Result<SurfaceMesh> load_surface_mesh(const std::string& path, Warnings& warnings);

/// Writes `mesh` as Wavefront OBJ (v/f lines, 1-based, shortest round-trip decimals). Writes
/// `path`.tmp then renames it, so `path` is never half-written. Error if a triangle's vertex
/// index is out of range.
Status save_surface_obj(const SurfaceMesh& mesh, const std::string& path);

}  // namespace quilt
