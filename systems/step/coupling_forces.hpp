// Stage 2b of DESIGN §1: the coupling elements' forces and Jacobians, exact (every coupling
// element). One coupling element e with force f_e and stiffness K_e at the world positions of
// its vertices contributes G_eᵀ f_e to the generalized force and G_eᵀ K_e G_e to the stiffness,
// G_e stacking the G_k of its vertices against the Q of their owners (DESIGN §2): the rows of
// G_eᵀ f_e are the paper's reduced coupling forces F, net forces f and torques τ.
// Method springs adds zero-length springs between duplicated vertices the same way.
#pragma once
#include <vector>

#include "quilt/components/sleep.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// One CouplingTerms per coupling group, sized once.
void init_coupling_terms(const SubspaceModel& model, UnifiedSystem& sys);

/// Fills every group's stiffness (when `stiffness`; PSD-projected elements when `project`), force and energy at the domains' state.
/// Needs DomainForces::local_positions of every domain (evaluate_domain_elasticity); with a
/// `prediction` (that call's), a group with a full-space owner is evaluated with every vertex
/// at its predicted position (`start_positions` keeps them now, and `energy` is taken there).
/// With `defer`, a group the fixed-r uniform kernels evaluate keeps its stiffness summed per
/// vertex pair (CouplingTerms::deferred) for assemble_force_and_stiffness to project; the
/// caller then reads no group's stiffness (the step's stages: the assembly comes next).
void evaluate_coupling(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                       bool stiffness, bool project, UnifiedSystem& sys, const FullSpacePrediction& prediction = {},
                       bool defer = false);

/// A group's whole H, its lower owner blocks filled from the upper ones where the kernel wrote
/// only those (CouplingTerms::upper): for checks, not the step (the assembly never forms it).
MatX full_group_stiffness(const CouplingTerms& c, const CouplingGroup& grp, const std::vector<DomainRef>& domains);

// reads: SubspaceModel, RigidFrame, ReducedState, DomainForces (local positions) · writes: UnifiedSystem (coupling chunks)
struct CouplingForces {
  static constexpr std::string_view name = "coupling_forces";
  static constexpr std::string_view stage = "coupling";
  using reads = Reads<SubspaceModel, RigidFrame, ReducedState, DomainForces, Basis, SandwichTerms, Asleep, WorldSettings>;
  using writes = Writes<UnifiedSystem>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
