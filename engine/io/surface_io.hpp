// Triangle surface meshes (.obj .ply .stl .off .gltf/.glb .fbx .dae ... through the importer of
// quilt::io_assimp): the detailed surfaces a renderer draws over a coarse tet mesh, the closed
// surfaces a tet mesh is generated from (engine/io/tetrahedralize) and rigid mesh shapes.
#pragma once
#include <string>

#include "quilt/components/surface_mesh.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

/// Reads a triangle surface file. Installed once at start-up (quilt::enable_assimp_import());
/// until then load_surface_mesh fails with an error saying so.
using SurfaceImporter = Result<SurfaceMesh> (*)(const std::string& path, Warnings& warnings);
void set_surface_importer(SurfaceImporter importer);
bool has_surface_importer();

/// Through the installed importer: loads every triangle of the file's scene into one mesh: all meshes, each placed by its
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
