// SurfaceEmbedding: where each point of a render surface sits in a (coarser) tet mesh, so the
// surface follows the simulated tets. Plain data; built and applied by engine/fem/
// surface_embedding.
#pragma once
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

struct SurfaceEmbedding {
  std::vector<int> tet;      ///< per point: the tet it rides, −1 for none (see embed_points)
  Eigen::Matrix4Xd weights;  ///< (4 × points) barycentric weights of tet's vertices, sum 1;
                             ///< negative ones extrapolate for points outside the mesh
  int outside = 0;           ///< points contained in no tet
  double max_outside_distance = 0.0;  ///< largest distance from such a point to its tet, metres
};

}  // namespace quilt
