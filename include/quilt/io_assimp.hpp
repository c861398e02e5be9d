// quilt::io_assimp: triangle-surface import through assimp (.obj .ply .stl .off .gltf/.glb .fbx
// .dae ...) for render skins, surface meshes tetrahedralized at load and rigid mesh shapes.
// Optional: link quilt::io_assimp and call enable_assimp_import() once before creating worlds
// that read such files; without it those files are refused with an error that says so.
#pragma once

namespace quilt {

/// Installs assimp as the importer of triangle surfaces (process-wide; safe to call again).
void enable_assimp_import();

}  // namespace quilt
