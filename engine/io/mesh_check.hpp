// Validation and light repair of tet meshes (loaded or generated): orientation, degenerate and
// duplicate tets, unreferenced vertices, disconnected pieces; plus summary statistics.
#pragma once
#include <optional>

#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

/// Checks `mesh` and repairs what can be repaired without changing its meaning:
///  * vertex index out of range, or a zero-volume tet (|V| < 1e-12 · bbox_diag³) → Error;
///  * negatively oriented tets are reoriented (vertices 2 and 3 swapped), one warning with
///    the count;
///  * unreferenced vertices are dropped, with a warning naming the first few; the kept
///    vertices' indices in the file go to mesh.source_vertex (all vertices unreferenced, or
///    no tets → Error);
///  * more than one connected piece (tets sharing a vertex) → warning with count and sizes;
///  * duplicate tets (same four vertices) → warning; kept.
/// Warnings are prefixed with mesh.source when it is set.
/// `unreferenced`: Drop for files (repaired as above); Refuse for meshes a program built in
/// memory, whose caller indexes its own vertices and would be surprised by a renumbering.
enum class UnreferencedVertices { Drop, Refuse };
Status check_and_repair_tet_mesh(TetMesh& mesh, Warnings& warnings,
                                 UnreferencedVertices unreferenced = UnreferencedVertices::Drop);

struct MeshStats {
  int vertices = 0;
  int tets = 0;
  int components = 0;      ///< connected pieces of tets (via shared vertices)
  int unreferenced = 0;    ///< vertices used by no tet
  int boundary_faces = 0;  ///< triangles used by exactly one tet
  double min_volume = 0.0;    ///< smallest signed tet volume
  double total_volume = 0.0;  ///< sum of signed tet volumes
  Vec3 bbox_min = Vec3::Zero();
  Vec3 bbox_max = Vec3::Zero();
};

/// Statistics of `mesh`. Precondition: vertex indices in range.
MeshStats compute_mesh_stats(const TetMesh& mesh);

namespace detail {

/// Volume below which a tet counts as degenerate: 1e-12 · (bbox diagonal)³.
double zero_volume_threshold(const TetMesh& mesh);

/// First tet (0-based) whose |signed volume| is below zero_volume_threshold(), if any.
/// Precondition: vertex indices in range.
std::optional<int> find_zero_volume_tet(const TetMesh& mesh);

/// First tet with a vertex index outside [0, vertex_count()), and that index.
std::optional<std::pair<int, int>> find_bad_vertex_index(const TetMesh& mesh);

/// Connected pieces by shared vertices: per-tet piece id (0..count-1), pieces numbered in
/// order of their first tet.
std::vector<int> tet_components(const TetMesh& mesh, int* count);

}  // namespace detail

}  // namespace quilt
