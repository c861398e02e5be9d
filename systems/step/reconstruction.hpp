// Stage 7 of DESIGN §1: full-space positions and velocities of only the vertices someone reads
// (SubspaceModel::read_vertices: probes, and the render surface unless reconstruct = "probes"),
// or of every vertex with reconstruct = "all", into the body's FullSpaceState.
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

/// Positions and velocities of the body's vertices in `vertices` (body ids; every vertex when
/// null) from its domains, into state (3n each).
void reconstruct_body(DomainReads registry, const SubspaceModel& model, const std::vector<int>* vertices,
                      FullSpaceState& state);

// reads: SubspaceModel, RigidFrame, ReducedState, Basis · writes: FullSpaceState
struct Reconstruction {
  static constexpr std::string_view name = "reconstruction";
  static constexpr std::string_view stage = "reconstruction";
  using reads = Reads<SubspaceModel, RigidFrame, ReducedState, Basis, SandwichTerms, DomainForces, Asleep, WorldSettings>;
  using writes = Writes<FullSpaceState>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
