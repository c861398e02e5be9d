// Stage 3 of DESIGN §1: external forces (gravity and queued user vertex forces).
#pragma once
#include "quilt/components/sleep.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/world_settings.hpp"
#include "quilt/engine/schedule/system.hpp"

namespace quilt {

// reads: Body, FemModel, WorldSettings · writes: StepForces, UserForces (taken and cleared)
struct ExternalForces {
  static constexpr std::string_view name = "external_forces";
  using reads = Reads<Body, FemModel, Asleep, WorldSettings>;
  using writes = Writes<StepForces, UserForces>;
  StepStatus run(Access<reads, writes> registry, const StepContext& ctx);
};

}  // namespace quilt
