// Stage 3 of DESIGN §1: external forces (gravity and queued user vertex forces).
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/system.hpp"

namespace quilt {

// reads: Body, FemModel, UserForces, WorldSettings · writes: StepForces, UserForces (cleared)
struct ExternalForces {
  static constexpr std::string_view name = "external_forces";
  using reads = Reads<Body, FemModel, UserForces, Asleep>;
  using writes = Writes<StepForces, UserForces>;
  StepStatus run(Registry& registry, const StepContext& ctx);
};

}  // namespace quilt
