// The step order of DESIGN §1, written in one place.
#pragma once
#include <vector>

#include "quilt/engine/schedule/scheduler.hpp"

namespace quilt {

/// Appends the step systems in order.
void build_pipeline(Scheduler& scheduler);

/// Components the scene loader creates (so the scheduler can check every read has a writer).
std::vector<ComponentId> loader_components();

}  // namespace quilt
