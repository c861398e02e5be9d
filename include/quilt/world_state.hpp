// WorldState: the dynamic state of a World between steps — everything a step reads from the
// previous one — so it can be recorded, replayed, or restored bit for bit. Plain data.
#pragma once
#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "quilt/engine/math/types.hpp"

namespace quilt {

/// One domain of a subspace body: its rigid frame and reduced coordinates.
struct DomainStateRecord {
  Vec3 c = Vec3::Zero();             ///< centre of mass, m
  Mat3 R = Mat3::Identity();         ///< rotation, local → world
  Vec3 v = Vec3::Zero();             ///< m/s
  Vec3 w = Vec3::Zero();             ///< rad/s
  Vec3 w_local_prev = Vec3::Zero();  ///< Rᵀω at the previous step start (the Euler force reads it)
  VecX q, qd;                        ///< (r) reduced coordinates and their rates
};

/// A body: full-space bodies carry x and v (3n); subspace bodies carry their domains.
struct BodyStateRecord {
  VecX x, v;
  std::vector<DomainStateRecord> domains;
  int level = 0;            ///< detail level (World::set_level); its modes are the domains' q sizes
  /// Sleeping (World::asleep): how long the body has been still and, while it sleeps, the
  /// dynamic rigid bodies asleep with it (ascending indices) and the bounds that wake it.
  bool asleep = false;
  double quiet_time = 0.0;  ///< s
  std::vector<int> island;
  Vec3 sleep_lo = Vec3::Zero(), sleep_hi = Vec3::Zero();  ///< m
};

/// A Bullet rigid body's pose and velocity.
struct RigidStateRecord {
  Vec3 position = Vec3::Zero();
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
  Vec3 velocity = Vec3::Zero();
  Vec3 angular_velocity = Vec3::Zero();
};

struct WorldState {
  std::int64_t step = 0;  ///< steps taken
  double time = 0.0;      ///< s
  std::vector<BodyStateRecord> bodies;    ///< BodyId order
  std::vector<RigidStateRecord> rigids;   ///< scene order of [[rigid]]
};

}  // namespace quilt
