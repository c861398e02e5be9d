// Cubature training poses from the body's own reduced simulation (issue 15). The rules stand
// in for the reduced forces at the states the runtime reaches, and those are states of the
// reduced model: so the poses come from the body's subspace simulation with exact forces,
// under the same random-force protocol as the full-space training (a random acceleration of
// up to 2 g per domain, changed every 12 steps of 1/60 s, a pose every 4 steps, no gravity),
// instead of from a full-space simulation projected onto the bases. A step then costs the
// reduced step (≈0.1 s on a 100K-tet body with exact forces) instead of a full-space Newton
// solve (≈5 s), so training takes seconds, not half an hour.
//
// The simulation runs in a World of its own, built from the body's description with its
// bases handed over in memory (nothing is re-baked or written), WorldSettings' defaults but
// for dt and gravity, and without cubature, probes, contact or a render surface. It lives here,
// above the bake, because it needs the whole step pipeline.
#pragma once
#include <functional>
#include <vector>

#include "quilt/engine/ecs/entity.hpp"
#include "quilt/engine/error.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "systems/bake/cubature_bake.hpp"

namespace quilt {

class Registry;

/// `count` poses of `body` (already built into `registry` with its bases, without cubature).
/// Errors for bodies the reduced simulation cannot stand in for (attachments to rigid bodies,
/// method springs); the caller then trains in full space. `progress` hears the fraction done.
Result<std::vector<TrainingPose>> reduced_training_poses(const SceneDesc& scene, const BodyDesc& desc,
                                                         const Registry& registry, Entity body, int count, int seed,
                                                         const std::function<void(double)>& progress = {});

}  // namespace quilt
