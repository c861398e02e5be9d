// Sleeping (issue 18): a body at rest, with the rigid bodies resting on it, drops out of the
// step until something disturbs it. Asleep is the tag every step stage's view excludes; the
// body entity and each of its domain entities carry it while the body sleeps. Plain data.
#pragma once
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

/// `[body.sleep]`, resolved per body at load.
struct SleepSettings {
  bool enabled = false;
  /// Kinetic energy per kilogram below which the body counts as still, J/kg (1e-5: an rms
  /// speed of 4.5 mm/s); the rigid bodies in its island must be as still.
  double energy = 1e-5;
  double time = 0.5;  ///< s it must stay still before it sleeps
};

/// Tag: the entity (a body, or a domain of one) takes no part in the step.
struct Asleep {};

/// On every body entity: how long it has been still and, while it sleeps (the Asleep tag on
/// it), what it holds.
struct SleepState {
  SleepSettings settings;
  double quiet_time = 0.0;    ///< s the body (and its island) has been below the threshold
  /// While the body holds the Asleep tag: the dynamic rigid bodies put to sleep with it
  /// (RigidWorld indices, ascending).
  std::vector<int> island;
  /// Bounds of its contact vertices when it fell asleep, grown by the contact margin: a rigid
  /// body moving into them wakes it.
  Vec3 lo = Vec3::Zero(), hi = Vec3::Zero();
};

}  // namespace quilt
