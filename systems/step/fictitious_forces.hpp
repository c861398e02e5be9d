// Stage 1 of DESIGN §1: fictitious forces of each free domain's moving frame, explicit, from
// the precomputed sandwich terms (paper Eq. 3–4, DESIGN §2), in the local frame with ω̂ = Rᵀω:
//   Uᵀf_fic = −Σ_a ω̂̇_a (s_a + S_a q) − 2 Σ_a ω̂_a S_a q̇ − Σ_ab ω̂_a ω̂_b (t_ab + T_ab q).
// With inertia = "exact" the Euler term (ω̂̇) is carried by the mass matrix instead.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/domain.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "quilt/world_settings.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Uᵀ f_fic of one domain; `w_local_dot` is ω̂̇ (zero to omit the Euler term).
void compute_fictitious_force(const SandwichData& s, const Vec3& w_local, const Vec3& w_local_dot,
                              const ReducedState& state, VecX& out);

/// ∂F/∂Q_i of the velocity-dependent inertial terms of one free domain at its current state
/// (nq × nq, zero for an anchored one): Coriolis and centrifugal in the deformation rows, the
/// gyroscopic term (−ω × Iω, or with exact inertia −R(2Σm x̃ × (ω̂ × U_k q̇) + ω̂ × J(q) ω̂)) in
/// the ω rows. With it the unified solve takes them implicitly (linearised at the step-start
/// velocities) instead of the paper's explicit forces; the Euler term stays explicit.
/// Also, with `P`, their derivative by the domain's shape and orientation at fixed velocities
/// (columns q and θ, δθ the world-frame rotation R' = exp([δθ]×)R; nq × nq): the local-frame
/// terms see ω̂ = Rᵀω turn and the deformed inertia change. Omitting P while the coupling's
/// geometric terms are in the tangent lets the coupling forces turn with a domain while the
/// centrifugal force it balances does not: a free bar spun at 10 rad/s (3 domains, h = 1/60)
/// then blew up in six steps.
void fictitious_velocity_jacobian(const DomainRef& d, InertiaModel inertia, const VecX& vertex_mass,
                                  Eigen::Ref<MatX> J, MatX* P = nullptr);

// reads: Domain, RigidFrame, ReducedState, SandwichTerms, WorldSettings · writes: DomainForces
struct FictitiousForces {
  static constexpr std::string_view name = "fictitious_forces";
  static constexpr std::string_view stage = "domain dynamics";
  using reads = Reads<Domain, RigidFrame, ReducedState, SandwichTerms, Asleep, WorldSettings>;
  using writes = Writes<DomainForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
