#include "systems/step/rigid_dynamics.hpp"

#include "quilt/engine/contact/rigid_world.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/sleep.hpp"

namespace quilt {

StepStatus RigidDynamics::run(Access<reads, writes> registry, const StepContext& ctx) {
  RigidScenery* scenery = registry.try_context<RigidScenery>();
  if (!scenery || !scenery->world) return {};
  RigidWorld& world = *scenery->world;
  const double h = ctx.h;
  Vec3 impulse = Vec3::Zero();
  registry.view<StepForces>(kAwakeOnly).each([&](Entity e, StepForces& forces) {
    if (forces.contacts.empty()) return;
    const SubspaceModel* model = registry.try_get<const SubspaceModel>(e);
    const UnifiedSystem* sys = registry.try_get<const UnifiedSystem>(e);
    thread_local std::vector<DomainRef> domains;
    domains.clear();
    if (model) gather_domains(registry, *model, *model->partition, domains);
    for (VertexContact& c : forces.contacts) {
      if (model && sys) {
        // v'_k = G_k Q' with the step-start G_k the solve used, so the reaction is exactly the
        // force the linear system applied to the body (momentum is conserved to round-off).
        const DomainRef& d = domains[static_cast<std::size_t>(c.domain)];
        const auto Q = sys->solution.segment(d.offset, d.nq);
        Vec3 v = c.R * (d.basis->U.middleRows<3>(3 * c.local) * Q.head(d.r));
        if (d.nq > d.r) v += Q.segment<3>(d.r) + Q.segment<3>(d.r + 3).cross(c.r);
        const Vec3 u = c.rigid_velocity_end;
        const double p = c.depth - h * c.normal.dot(v - (c.coupled ? u : Vec3::Zero()));
        c.force = c.kn * p * c.normal + c.D * (u - v);
      }
      // Full-space bodies set c.force in their Newton solve.
      world.apply_force(c.rigid, -c.force, c.x0);
      if (world.is_dynamic(c.rigid)) impulse -= h * c.force;
    }
  });
  scenery->contact_impulse = impulse.norm();
  world.step(h);
  return {};
}

}  // namespace quilt
