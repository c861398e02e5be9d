// Making a tet mesh from a closed triangle surface (a scene that gives only a surface) by
// running the TetGen program, with results cached on disk by content hash.
#pragma once
#include <string>

#include "quilt/components/surface_mesh.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

struct TetrahedralizeSettings {
  double max_radius_edge = 1.5;    ///< tetgen -q radius-edge bound (> 1); 0 = no quality refinement
  double min_dihedral_deg = 0;     ///< tetgen -q/<angle> (degrees, < 70); 0 = tetgen's default
  double max_volume = 0;           ///< tetgen -a, absolute, m³; 0 = no volume bound
  bool preserve_surface = false;   ///< tetgen -Y: no Steiner points on the surface
  std::string program = "tetgen";  ///< looked up on PATH unless it contains a '/'; not hashed
};

/// Tetrahedralizes the volume enclosed by `surface`, which must be closed (every edge shared by
/// at least two triangles). Runs `tetgen -pq<ratio>[/<angle>][a<volume>][Y]zQ` on a .smesh in a
/// temporary folder (removed afterwards; tetgen's output goes to a log there) and loads the
/// result with load_tet_mesh; the mesh's `source` is surface.source.
///
/// With a non-empty `cache_dir`, the result is cached as `cache_dir`/<16 hex digits>.tet.msh,
/// keyed by a hash of the surface geometry, the settings that change the mesh and a format
/// version; a hit loads that file instead of running tetgen (`*cache_hit` says which). A cache
/// file that cannot be read or written only costs a warning.
///
/// Errors name surface.source: bad settings, an index out of range, a non-finite position, an
/// open surface (with the first boundary edge), tetgen not installed, and tetgen failing (with
/// the tail of its log and, where it finds any, the self-intersections tetgen -d reports).
Result<TetMesh> tetrahedralize_surface(const SurfaceMesh& surface,
                                       const TetrahedralizeSettings& settings,
                                       const std::string& cache_dir, Warnings& warnings,
                                       bool* cache_hit = nullptr);

}  // namespace quilt
