// StepForces: per-step force scratch written by external_forces and read by the solvers.
#pragma once
#include <vector>

#include "quilt/components/contact.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct VertexForce {
  int vertex = 0;
  Vec3 force = Vec3::Zero();  ///< N
};

/// Forces a user queued between steps (consumed and cleared by external_forces).
struct UserForces {
  std::vector<VertexForce> pending;
};

struct StepForces {
  VecX external;  ///< (3n) gravity + user forces this step, N (full-space bodies only)
  std::vector<VertexForce> point;  ///< user forces this step (every body)
  std::vector<VertexContact> contacts;  ///< rigid contacts found at the step start
};

}  // namespace quilt
