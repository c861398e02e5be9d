// Sleeping (issue 18): a body that has stayed still, with the dynamic rigid bodies resting on
// it (its island), stops taking part in the step; every step stage's view excludes the Asleep
// tag, so a sleeping body costs the two sleep stages' few comparisons and nothing else.
//
// SleepWake runs first: it wakes a sleeping body when a rigid body that is moving (or that
// Bullet woke: another rigid body hit one of its island) reaches into the bounds of its
// contact vertices, so the contact is detected in the same step. SleepUpdate runs last: a
// body whose kinetic energy per kilogram, and every island member's, stays below
// [body.sleep] energy for [body.sleep] time falls asleep with zero velocity, its island with
// it. World wakes bodies on user forces, state changes and edits of the rigid scenery.
#pragma once
#include "quilt/components/body.hpp"
#include "quilt/components/basis.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/access.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"

#include <vector>

namespace quilt {

/// Every step stage's views leave sleeping bodies and their domains out with this.
inline constexpr Exclude<Asleep> kAwakeOnly{};

/// What waking reads and writes (the tags of the body and its domains, Bullet's sleep flags).
using WakeAccess = Access<Reads<SubspaceModel>, Writes<SleepState, Asleep, RigidScenery>>;
/// What putting to sleep reads and writes (waking's, the velocities zeroed, the contact bounds).
using SleepAccess = Access<Reads<SubspaceModel, StepForces, ContactProxies>,
                           Writes<SleepState, Asleep, RigidScenery, RigidFrame, ReducedState, FullSpaceState>>;

/// Wakes `body` (a body entity) if it sleeps: drops the tags, restarts its quiet time and
/// wakes its island. Returns whether it slept.
bool wake_body(WakeAccess registry, Entity body);
/// Puts `body` to sleep now (velocities zeroed, island asleep), whatever its energy.
void sleep_body(SleepAccess registry, Entity body);
/// Puts `body` back to sleep as a recorded state had it (World::restore): its island and
/// bounds as given, its velocities as they were restored.
void restore_sleep(SleepAccess registry, Entity body, const std::vector<int>& island, const Vec3& lo, const Vec3& hi);
/// Wakes every sleeping body whose island holds rigid body `rigid` or whose bounds overlap
/// its shape (it was removed, moved or placed there). Returns how many woke.
int wake_bodies_at_rigid(WakeAccess registry, int rigid);

// reads: SleepState, Asleep, SubspaceModel · writes: Asleep, SleepState, RigidScenery (Bullet's sleep flags)
struct SleepWake {
  static constexpr std::string_view name = "sleep_wake";
  using reads = Reads<SleepState, Asleep, SubspaceModel>;
  using writes = Writes<Asleep, SleepState, RigidScenery>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

// reads: Body, StepForces, UnifiedSystem, FemModel, ContactProxies (and each domain, gathered)
// writes: Asleep, SleepState, RigidFrame, ReducedState, FullSpaceState (velocities zeroed), RigidScenery
struct SleepUpdate {
  static constexpr std::string_view name = "sleep_update";
  using reads = Reads<Body, StepForces, UnifiedSystem, FemModel, SubspaceModel, ContactProxies, Basis, SandwichTerms,
                      DomainForces>;
  using writes = Writes<Asleep, SleepState, RigidFrame, ReducedState, FullSpaceState, RigidScenery>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
