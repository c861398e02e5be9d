#include "systems/step/rigid_dynamics.hpp"

#include "quilt/engine/contact/rigid_world.hpp"
#include "systems/step/sleep.hpp"

namespace quilt {

StepStatus RigidDynamics::run(Access<reads, writes> registry, const StepContext& ctx) {
  RigidScenery* scenery = registry.try_context<RigidScenery>();
  if (!scenery || !scenery->world) return {};
  RigidWorld& world = *scenery->world;
  const double h = ctx.h;
  Vec3 impulse = Vec3::Zero();
  // The forces on the deformable bodies were fixed after their solve (ContactImpulses for
  // subspace bodies, the Newton solve for full-space ones).
  registry.view<const StepForces>(kAwakeOnly).each([&](Entity, const StepForces& forces) {
    for (const VertexContact& c : forces.contacts) {
      world.apply_force(c.rigid, -c.force, c.x0);
      if (world.is_dynamic(c.rigid)) impulse -= h * c.force;
    }
  });
  scenery->contact_impulse = impulse.norm();
  world.step(h);
  return {};
}

}  // namespace quilt
