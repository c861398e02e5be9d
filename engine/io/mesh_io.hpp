// Tet mesh file I/O: loading Gmsh .msh (ASCII 2.2 / 4.1), TetGen .node/.ele and VegaFEM .veg,
// and saving Gmsh 4.1 ASCII. Loaded meshes pass check_and_repair_tet_mesh().
#pragma once
#include <string>

#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/load_limits.hpp"

namespace quilt {

/// Loads a tet mesh, choosing the reader by extension:
///  * .msh        Gmsh ASCII 2.2 or 4.1; 4-node tetrahedra (type 4) are kept, every other
///                element type is skipped with one warning giving the counts;
///  * .node/.ele  TetGen (either file may be named; the sibling is found next to it); the index
///                base, 0 or 1, is the first index in the .node file;
///  * .veg        VegaFEM (*VERTICES, *ELEMENTS TET, 1-based; other sections ignored).
/// Errors name the file and 1-based line. The result is positively oriented (reoriented tets,
/// unreferenced vertices, disconnected pieces and duplicate tets are reported in `warnings`).
/// Meshes larger than `limits` are refused.
Result<TetMesh> load_tet_mesh(const std::string& path, Warnings& warnings, const LoadLimits& limits = {});

/// Writes `mesh` as Gmsh 4.1 ASCII (one volume entity, node tags 1..n, shortest round-trip
/// decimal coordinates), through write_file_atomic: `path` is never half-written.
Status save_tet_mesh_msh(const TetMesh& mesh, const std::string& path);

}  // namespace quilt
