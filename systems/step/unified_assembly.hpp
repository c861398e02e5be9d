// Stage 4 of DESIGN §1: one linear system per body over all domains (paper Eq. 9–10,
// DESIGN §2 "One-step backward Euler"):
//   A = M̃ + h D̃ + h² K̃,   b = M̃ Q + h F,
// K̃ = blockdiag(Uᵀ K U) + Σ_coupling G_eᵀ K_e G_e, D̃ = α M̃ + β K̃ (Rayleigh, at the step
// start), F = F_int + Σ G_eᵀ f_e + F_fic + F_ext − gyroscopic. M̃ is the paper's block-diagonal
// rest inertia or the exact floating-frame mass (WorldSettings::inertia).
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

/// Sizes the system's matrices and vectors once.
void init_unified_system(const SubspaceModel& model, UnifiedSystem& sys);

/// Q of every domain (the unified velocity vector) from the domains' state.
void gather_velocity(const std::vector<DomainRef>& domains, VecX& Q);

/// sys.force (and sys.stiffness when `stiffness`) from the evaluated stages at the domains'
/// current state; sys.external gets the gravity and user-force part alone.
void assemble_force_and_stiffness(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                                  const StepForces& forces, const Vec3& gravity, bool stiffness,
                                  UnifiedSystem& sys);

/// A and b with the body's forces linearised about its common rigid motion's landing state
/// (full tangent, free bodies); M̃, Q, D̃ and the forces as assemble_step_start leaves them.
void assemble_predicted(const SubspaceModel& model, const std::vector<DomainRef>& domains, double h,
                        UnifiedSystem& sys);

/// At the step start: M̃, Q, D̃ and then A and b.
void assemble_step_start(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                         const RayleighDamping& damping, double h, UnifiedSystem& sys);

// reads: SubspaceModel, DomainForces, RigidFrame, ReducedState, StepForces, FemModel, WorldSettings · writes: UnifiedSystem
struct UnifiedAssembly {
  static constexpr std::string_view name = "unified_assembly";
  using reads = Reads<SubspaceModel, DomainForces, RigidFrame, ReducedState, Basis, SandwichTerms, StepForces, FemModel,
                      Asleep, WorldSettings>;
  using writes = Writes<UnifiedSystem>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
