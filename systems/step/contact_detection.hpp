// Stage 3 of DESIGN §1 (contacts): which contact proxies (boundary vertices) of each body are
// inside, or will reach within this step, a Bullet rigid shape, with the implicit contact terms
// of each (normal spring, damping, regularized Coulomb friction). The solvers read them from
// StepForces: unified_assembly through G_k, full_space_implicit in its incremental potential.
// Culling: one Bullet query per domain, whose points' bounding box is tested against each
// shape's first.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/contact.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

// reads: ContactProxies, FullSpaceState, FemModel, SubspaceModel, RigidFrame, ReducedState, Basis, RigidScenery · writes: StepForces (contacts)
/// The thin shell outside the shapes (a hundredth of a boundary edge) inside which a proxy
/// still counts as touching; the detection and the sleeping bodies' wake bounds both use it.
inline double contact_shell(const ContactProxies& p) { return 0.01 * p.mean_edge; }

/// The contact list's capacity, reserved when the proxies are built (and rebuilt by a cut):
/// room for every proxy touching two shapes at once and the three axis springs of each
/// attached vertex, so the detection allocates nothing while the set stays within it (it
/// reports StepFlag::ContactCapacityExceeded when it does not).
inline std::size_t reserved_contacts(const ContactProxies& p) { return 2 * p.vertices.size() + 3 * p.attached.size(); }

struct ContactDetection {
  static constexpr std::string_view name = "contact_detection";
  static constexpr std::string_view stage = "contact";
  using reads = Reads<Body, ContactProxies, FullSpaceState, FemModel, SubspaceModel, RigidFrame, ReducedState, Basis,
                      SandwichTerms, DomainForces, Asleep, RigidScenery>;
  using writes = Writes<StepForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
