#include "systems/pipeline.hpp"

#include "components/body.hpp"
#include "components/full_space_state.hpp"
#include "components/full_space_workspace.hpp"
#include "components/pins.hpp"
#include "components/probe.hpp"
#include "components/render_surface.hpp"
#include "components/tet_mesh.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "systems/step/external_forces.hpp"

namespace quilt {

void build_pipeline(Scheduler& scheduler) {
  // 1–2 (fictitious forces, cubature evaluation) and 4–7 of the subspace pipeline arrive with
  // the multi-domain method; full-space bodies need only these two stages.
  scheduler.add<ExternalForces>();     // 3. gravity, user forces
  scheduler.add<FullSpaceImplicit>();  // reference: backward Euler, Newton to tolerance
}

std::vector<ComponentId> loader_components() {
  return {ComponentId::of<Body>(),      ComponentId::of<TetMesh>(),   ComponentId::of<FemModel>(),
          ComponentId::of<Pins>(),      ComponentId::of<Probes>(),    ComponentId::of<FullSpaceState>(),
          ComponentId::of<UserForces>(), ComponentId::of<FullSpaceWorkspace>(), ComponentId::of<StepForces>(), ComponentId::of<RenderSurface>()};
}

}  // namespace quilt
