// Stage 6 of DESIGN §1: the new state from the solved velocities Q' (DESIGN §2):
//   q' = q + h q̇',  c' = c + h v',  R' = exp(h[ω']×) R  (re-orthonormalised).
// Also ReducedNewton, the optional extra Newton iterations on the same step (paper: one).
#pragma once
#include <vector>

#include "quilt/components/body.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/sleep.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

struct BodyMotion;  // systems/step/momentum_correction.hpp

/// Moves every domain by Q' over h in place (frame and reduced coordinates). With a common
/// motion (a body without anchored domains) the body's common rigid motion is integrated
/// exactly and only each domain's motion relative to it linearly (see the definition).
/// `start`, when given, is body_motion(domains) at their current (start) state: callers that
/// advance copies of one start state many times (Newton trials, the momentum correction's
/// root search) compute it once.
void advance_domains(const std::vector<DomainRef>& domains, const VecX& Q, double h, CommonMotion common,
                     StateWrite write, const BodyMotion* start = nullptr);
/// The common motion this step's solve was linearised for (about the prediction only when
/// assemble_predicted ran; a contact step falls back to the start).
inline CommonMotion step_motion(const SubspaceModel& model, const UnifiedSystem& sys) {
  if (model.common_motion == CommonMotion::AboutPrediction && !sys.predicted) return CommonMotion::AboutStart;
  return model.common_motion;
}

/// Extra Newton iterations k = 2..newton_iterations on the step's nonlinear equations
///   r(Q') = (M̃ + hD̃) Q' − M̃ Q − h F(x(Q')) = 0
/// (F elastic, coupling and external at the trial state x(Q'); fictitious and gyroscopic terms
/// frozen at the step start), J = M̃ + hD̃ + h²K̃(x(Q')), with a backtracking line search on
/// the mass-weighted residual. The first iteration is the one-step solve itself.
// reads: Body, SubspaceModel, StepForces, RigidFrame, ReducedState, WorldSettings
// writes: UnifiedSystem, DomainForces (the trial states' forces; the last is the accepted one's)
struct ReducedNewton {
  static constexpr std::string_view name = "reduced_newton";
  static constexpr std::string_view stage = "newton iterations";
  using reads = Reads<Body, SubspaceModel, StepForces, RigidFrame, ReducedState, Basis, SandwichTerms, Asleep,
                      WorldSettings>;
  using writes = Writes<UnifiedSystem, DomainForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

// reads: Body, SubspaceModel, UnifiedSystem · writes: RigidFrame, ReducedState
struct StateUpdate {
  static constexpr std::string_view name = "state_update";
  using reads = Reads<Body, SubspaceModel, UnifiedSystem, Basis, SandwichTerms, DomainForces, Asleep, WorldSettings>;
  using writes = Writes<RigidFrame, ReducedState>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
