// Stage 1 of DESIGN §1: fictitious forces of each free domain's moving frame, explicit, from
// the precomputed sandwich terms (paper Eq. 3–4, DESIGN §2), in the local frame with ω̂ = Rᵀω:
//   Uᵀf_fic = −Σ_a ω̂̇_a (s_a + S_a q) − 2 Σ_a ω̂_a S_a q̇ − Σ_ab ω̂_a ω̂_b (t_ab + T_ab q).
// With inertia = "exact" the Euler term (ω̂̇) is carried by the mass matrix instead.
#pragma once
#include "quilt/components/domain.hpp"
#include "quilt/components/domain_forces.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

/// Uᵀ f_fic of one domain; `w_local_dot` is ω̂̇ (zero to omit the Euler term).
void compute_fictitious_force(const SandwichData& s, const Vec3& w_local, const Vec3& w_local_dot,
                              const ReducedState& state, VecX& out);

// reads: Domain, RigidFrame, ReducedState, SandwichTerms, WorldSettings · writes: DomainForces
struct FictitiousForces {
  static constexpr std::string_view name = "fictitious_forces";
  static constexpr std::string_view stage = "domain dynamics";
  using reads = Reads<Domain, RigidFrame, ReducedState, SandwichTerms>;
  using writes = Writes<DomainForces>;
  StepStatus run(Registry& registry, const StepContext& ctx);
};

}  // namespace quilt
