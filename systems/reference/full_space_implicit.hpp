// Full-space backward Euler with Newton to tolerance: the reference every accuracy number is
// measured against (DESIGN §2 "Ground truth").
//
// Each step minimises the incremental potential over x' (pinned dofs held at their targets):
//   Φ(x') = ½ (x'−y)ᵀ M (x'−y) + h² Ψ(x') − h² f_extᵀ x' + (h/2)(x'−x)ᵀ D (x'−x),
//   y = x + h v,   D = αM + βK(x)  (Rayleigh, stiffness frozen at the step start),
// whose gradient g = M(x'−y) − h²(f(x') + f_ext) + hD(x'−x) vanishes at the backward Euler
// solution. Newton uses H = M + hD + h²K(x') with K PSD-projected per element, so every
// direction is a descent direction and the backtracking line search on Φ is well defined.
// Then v' = (x'−x)/h.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/full_space_workspace.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

/// Prepares the workspace (pattern copies, pinned and diagonal indices) for one body.
void init_full_space_workspace(const FemModel& fem, const Pins& pins, FullSpaceWorkspace& ws);

/// out += s K v, column by column (Eigen's sparse × dense product evaluates into a temporary).
void add_sparse_product(const SparseMat& K, const VecX& v, double s, VecX& out);

/// ws.A = M + hD + h²·ws.K (D = αM + β·ws.K_damping), plus the contacts' terms, pinned rows and
/// columns replaced by identity; factorized. False if not positive definite.
bool build_and_factorize(const FemModel& fem, const Pins& pins, double h, FullSpaceWorkspace& ws,
                         const std::vector<VertexContact>* contacts = nullptr);
/// ws.A as build_and_factorize makes it, not factorized.
void build_system_matrix(const FemModel& fem, const Pins& pins, double h, FullSpaceWorkspace& ws,
                         const std::vector<VertexContact>* contacts = nullptr);

/// One backward Euler step of one body in place. On failure the state is left unchanged.
/// `contacts` add their penalty terms to Φ: h²·½kₙ(d₀ − n·(x'−x₀))² for the normal spring (on
/// the surface linearized at the step start, for the contacts contact_detection found active:
/// the same model as the subspace solve) and
/// (h/2)(x'−x)ᵀD(x'−x) − h²(D v_rigid)ᵀ(x'−x) for contact damping and friction; each
/// contact's `force` is set to what the step applied.
StepStatus step_full_space(const FemModel& fem, const Pins& pins, const VecX& external_force,
                           const WorldSettings& settings, double h, FullSpaceState& state,
                           FullSpaceWorkspace& ws, std::vector<VertexContact>* contacts = nullptr);

// reads: Body, FemModel, Pins, WorldSettings · writes: FullSpaceState, FullSpaceWorkspace,
// StepForces (the contacts' applied forces)
struct FullSpaceImplicit {
  static constexpr std::string_view name = "full_space_implicit";
  static constexpr std::string_view stage = "full space";
  using reads = Reads<Body, FemModel, Pins, Asleep, WorldSettings>;
  using writes = Writes<FullSpaceState, FullSpaceWorkspace, StepForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
