// How many equal substeps a world step takes so that no free body's common rotation turns by
// more than `[solver] max_turn` radians in one (issue 16: a thrown body keeps spinning).
//
// One linearised step of the unified system cannot follow a fast spin however it is iterated:
// on the free 1 m bar of tests/physics/rotation_test (4,152 tets, 3 domains × 20 modes, E = 1e7,
// h = 1/60) the step with the momentum correction keeps the spin, energy and the centrifugal
// stretch at 10 rad/s (0.17 rad a step: energy 0.04%, stretch +2.1%) but not beyond: 15 rad/s
// (0.25 rad) +11% stretch, 20 rad/s (0.33 rad) energy +3%, 25 rad/s +13%, 30 rad/s blows up,
// and 40 rad/s (0.67 rad, 38°) fails its energy check in step 12 with 1, 2 or 3 Newton
// iterations alike (the solve alone is stable there but keeps 0.21 of the spin, full-space
// backward Euler 0.14). At h = 1/120 the same 40 rad/s keeps 0.972 (physics: 0.968). So the
// world steps in k = ⌈h|ω̄|/max_turn⌉ substeps of h/k (at most `kMaxSpinSubsteps`) while a free
// body spins that fast, and in one step otherwise: the cost is k× for those steps only.
// DEVIATION from the paper (one step of h whatever the spin): chosen by the measurements above.
#pragma once
#include <vector>

#include "quilt/engine/ecs/registry.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Substeps a world step takes at most for a fast spin.
inline constexpr int kMaxSpinSubsteps = 8;

/// k for this step: 1 when max_turn ≤ 0 or no awake free subspace body turns faster than
/// max_turn / h (ω̄ = I⁻¹L of its domains, exact inertia about their centre of mass).
/// `domains` is the caller's scratch (kept, so a warm step allocates nothing).
int spin_substeps(Registry& registry, const std::vector<Entity>& bodies, double h, double max_turn,
                  std::vector<DomainRef>& domains);

}  // namespace quilt
