// Stage 3 of DESIGN §1: external forces (gravity and queued user vertex forces).
#pragma once
#include "components/body.hpp"
#include "components/fem_model.hpp"
#include "components/step_forces.hpp"
#include "engine/ecs/registry.hpp"
#include "engine/schedule/system.hpp"

namespace quilt {

// reads: Body, FemModel, UserForces, WorldSettings · writes: StepForces, UserForces (cleared)
struct ExternalForces {
  static constexpr std::string_view name = "external_forces";
  using reads = Reads<Body, FemModel, UserForces>;
  using writes = Writes<StepForces, UserForces>;
  StepStatus run(Registry& registry, const StepContext& ctx);
};

}  // namespace quilt
