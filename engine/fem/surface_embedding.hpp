// Embedding a detailed render surface in a coarse simulation tet mesh: each surface point is
// tied to one tet by barycentric weights at rest, and follows that tet's vertices every frame.
#pragma once
#include "quilt/components/surface_embedding.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

/// Embeds each column of `points` (3 × m, rest space) in `mesh`:
///  * a point inside a tet (every barycentric ≥ −1e-9) takes the lowest-index such tet;
///  * any other point takes the tet nearest to it (Euclidean distance to the solid tet, ties to
///    the lowest index) with that tet's unclamped barycentrics, i.e. affine extrapolation, so a
///    surface slightly outside a coarse mesh rides it smoothly; these are counted in `outside`.
/// Weights reconstruct the rest point exactly (up to rounding) in both cases. Tets with zero
/// volume are never chosen; a non-finite point, or any point of a mesh with no usable tet, gets
/// tet −1 and zero weights (and is not counted in `outside`). Searches an AABB tree over the
/// tets (O(log tets) per point near the mesh); OpenMP-parallel over points, with results
/// independent of the thread count.
SurfaceEmbedding embed_points(const TetMesh& mesh, const Mat3X& points);

/// Positions of the embedded points for stacked vertex positions `x` ([x0 y0 z0 x1 ...], 3n).
/// `out` is resized only when its size is wrong, so a per-frame call does not allocate.
/// OpenMP-parallel above 4096 points. Points with tet −1 are written as zero.
void apply_embedding(const SurfaceEmbedding& embedding, const TetMesh& mesh,
                     const Eigen::Ref<const VecX>& x, Mat3X& out);

}  // namespace quilt
