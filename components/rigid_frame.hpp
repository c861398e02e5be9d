// RigidFrame: the rigid motion of one domain (DESIGN §2 "Domain state"), on the domain entity.
// A vertex k of the domain sits at x_k = c + R (X̂_k + U_k q). An anchored domain keeps
// c = c̄, R = I, v = ω = 0 and has no rigid unknowns.
#pragma once
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct RigidFrame {
  Vec3 c = Vec3::Zero();      ///< centre of mass, m
  Mat3 R = Mat3::Identity();  ///< rotation, local → world (kept orthonormal)
  Vec3 v = Vec3::Zero();      ///< linear velocity, m/s (world)
  Vec3 w = Vec3::Zero();      ///< angular velocity ω, rad/s (world)
  /// ω̂ = Rᵀω at the previous step start: the paper's explicit Euler force needs ω̂̇.
  Vec3 w_local_prev = Vec3::Zero();
  bool anchored = false;
};

}  // namespace quilt
