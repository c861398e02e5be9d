// Stage 6 of DESIGN §1, before the state update: a free body keeps its angular momentum.
// Backward Euler cannot (L′ − L = h Σ m v′ × v: a spinning two-mass spring converged keeps ~0.5
// of L after 1 s at h = 1/60); on the free bar of tests/physics/rotation_test (3 domains, 10
// rad/s, h = 1/60) the solve alone keeps 0.65 of it after 1 s. The correction adds one common
// angular velocity δω = α I⁻¹L̂ to every domain (ω_i += δω, v_i += δω × a_i, a_i the arm from
// the centre of mass where the step leaves the domains), which
// leaves the deformation rates, the linear momentum and the centre of mass as the solve gave
// them, with α such that |L| about the centre of mass after the state update is
//   |L(t) + h T(F_ext − D̃ Q')|,
// the torque of the external and damping forces alone (the elastic and coupling forces are
// internal: their torque vanishes). L is measured exactly (deformed inertia and the
// deformation–rotation coupling, whatever inertia model the solve uses); the frames' turn with
// δω makes α a scalar root, found by secant steps to round-off.
// Only the magnitude is restored on a fast turn; the direction is the solve's. Restoring the
// whole vector (a 3 × 3 Newton solve for δω) injects spin about the body's axis of least inertia
// whenever the solve tilts L, and the next solve answers it with the opposite spin, larger: on
// the same bar at 10 rad/s the twirl grew every step and the energy rose 38% in 1 s (stable up
// to 7 rad/s, h|ω̄| = 0.117). The whole vector is restored where the magnitude cannot do:
//  * on a contact step: the contact forces were fixed at Q′ (ContactImpulses) and their torque
//    about the centre of mass, (x₀ − c) × f at the arm where the rigid body takes −f, joins the
//    target, so the pair exchanges angular momentum exactly (a body hit at rest has no direction
//    a magnitude could keep);
//  * on a slow turn, h|ω̄| ≤ 0.02, where the angular momentum is mostly the vibration's and the
//    solve tilts it (after a central hit: 3e-3 rad a step).
// It stands aside for bodies with pins (their reactions are not known) and for the two-step
// baseline (set at load).
#pragma once
#include <vector>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Centre of mass of the domains (free ones; Σ m_i c_i / Σ m_i).
Vec3 domains_centre_of_mass(const std::vector<DomainRef>& domains);

/// Angular momentum about `p` of the full-space velocity field the free domains reconstruct at
/// their current shape with velocities Q, Σ_i m_i (c_i − p) × v_i + R_i (J_i(q) ω̂_i − B_i(q) q̇_i),
/// exactly (DESIGN §2 "exact inertia"); and, if asked, their inertia about p at that shape.
Vec3 domains_angular_momentum(const std::vector<DomainRef>& domains, const VecX& Q, const Vec3& p,
                              Mat3* inertia);
/// The same with the domains' own velocities.
Vec3 domains_angular_momentum(const std::vector<DomainRef>& domains, const Vec3& p);

/// The common rigid motion of a body's (free) domains: centre of mass, its velocity and the
/// angular velocity ω̄ = I⁻¹L (exact inertia about the centre of mass), from their own state.
struct BodyMotion {
  Vec3 com = Vec3::Zero();
  Vec3 v = Vec3::Zero();
  Vec3 w = Vec3::Zero();
};
BodyMotion body_motion(const std::vector<DomainRef>& domains);
/// The same with the velocities Q instead of the domains' own (positions from the domains).
BodyMotion body_motion(const std::vector<DomainRef>& domains, const VecX& Q);

/// Torque about `p` of a generalized force F over the unified vector: Σ_i τ_i + (c_i − p) × f_i.
Vec3 generalized_torque(const std::vector<DomainRef>& domains, const VecX& F, const Vec3& p);

// reads: SubspaceModel, StepForces (fixed contact forces), FemModel, the domains · writes: UnifiedSystem
struct MomentumCorrection {
  static constexpr std::string_view name = "momentum_correction";
  using reads = Reads<SubspaceModel, StepForces, FemModel, RigidFrame, ReducedState, Basis, SandwichTerms, DomainForces,
                      Asleep>;
  using writes = Writes<UnifiedSystem>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
