#include "systems/pipeline.hpp"

#include "quilt/world_settings.hpp"

#include "quilt/components/body.hpp"
#include "quilt/components/domain.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/full_space_workspace.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/probe.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "quilt/components/contact.hpp"
#include "systems/step/contact_detection.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/rigid_dynamics.hpp"
#include "systems/step/sleep.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/external_forces.hpp"
#include "systems/step/fictitious_forces.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/contact_impulses.hpp"
#include "systems/step/momentum_correction.hpp"
#include "systems/step/stability_check.hpp"
#include "systems/step/state_update.hpp"
#include "systems/step/unified_assembly.hpp"
#include "systems/step/unified_solve.hpp"

namespace quilt {

void build_pipeline(Scheduler& scheduler) {
  scheduler.add<SleepWake>();          // 0. sleeping bodies a moving rigid body reaches wake
  scheduler.add<FictitiousForces>();   // 1. explicit fictitious forces (sandwich terms)
  scheduler.add<DomainElasticity>();   // 2. domain internal forces and reduced stiffness
  scheduler.add<CouplingForces>();     // 2. coupling forces and Jacobians
  scheduler.add<ExternalForces>();     // 3. gravity, user forces
  scheduler.add<ContactDetection>();   // 3. Bullet contacts of the boundary vertices
  scheduler.add<UnifiedAssembly>();    // 4. one block system per body
  scheduler.add<UnifiedSolve>();       // 5. factorization and solve
  scheduler.add<ReducedNewton>();      // 5. optional further Newton iterations
  scheduler.add<ContactImpulses>();    // 6. contact forces fixed from the solved velocities
  scheduler.add<MomentumCorrection>(); // 6. a free body keeps its angular momentum
  scheduler.add<StateUpdate>();        // 6. q, c, R
  scheduler.add<StabilityCheck>();     // 6. non-finite state or energy jump fails the step
  scheduler.add<Reconstruction>();     // 7. the vertices someone reads
  scheduler.add<FullSpaceImplicit>();  // reference: full-space backward Euler, Newton to tolerance
  scheduler.add<RigidDynamics>();      // contact reactions on Bullet bodies, one Bullet step
  scheduler.add<SleepUpdate>();        // 8. bodies still long enough fall asleep
}

std::vector<ComponentId> loader_components() {
  return {ComponentId::of<Body>(),          ComponentId::of<TetMesh>(),
          ComponentId::of<FemModel>(),      ComponentId::of<Pins>(),
          ComponentId::of<Probes>(),        ComponentId::of<FullSpaceState>(),
          ComponentId::of<UserForces>(),    ComponentId::of<FullSpaceWorkspace>(),
          ComponentId::of<StepForces>(),    ComponentId::of<RenderSurface>(),
          ComponentId::of<Domain>(),        ComponentId::of<Basis>(),
          ComponentId::of<SandwichTerms>(), ComponentId::of<RigidFrame>(),
          ComponentId::of<ReducedState>(),  ComponentId::of<SubspaceModel>(),
          ComponentId::of<DomainForces>(),  ComponentId::of<UnifiedSystem>(),
          ComponentId::of<ContactProxies>(), ComponentId::of<SleepState>(),
          ComponentId::of<Asleep>(),  // World::wake / sleep / restore tag bodies between steps
          // Context values World sets before the first step.
          ComponentId::of<WorldSettings>(), ComponentId::of<RigidScenery>()};
}

}  // namespace quilt
