// FullSpaceState: positions and velocities of every vertex of a full-space body (hot).
#pragma once
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct FullSpaceState {
  VecX x;  ///< (3n) positions, m
  VecX v;  ///< (3n) velocities, m/s
};

}  // namespace quilt
