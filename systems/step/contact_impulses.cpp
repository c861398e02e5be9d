#include "systems/step/contact_impulses.hpp"

#include "systems/step/sleep.hpp"

namespace quilt {

Vec3 contact_force(const VertexContact& c, const DomainRef& d, const VecX& solution, double h) {
  const auto Q = solution.segment(d.offset, d.nq);
  Vec3 v = c.R * (d.basis->U.middleRows<3>(3 * c.local) * Q.head(d.r));
  if (d.nq > d.r) v += Q.segment<3>(d.r) + Q.segment<3>(d.r + 3).cross(c.r);
  const Vec3 u = c.rigid_velocity_end;
  const double p = c.depth - h * c.normal.dot(v - (c.coupled ? u : Vec3::Zero()));
  return c.kn * p * c.normal + c.D * (u - v);
}

StepStatus ContactImpulses::run(Access<reads, writes> registry, const StepContext& ctx) {
  registry.view<const SubspaceModel, const UnifiedSystem, StepForces>(kAwakeOnly).each(
      [&](Entity, const SubspaceModel& model, const UnifiedSystem& sys, StepForces& forces) {
        if (forces.contacts.empty()) return;
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        for (VertexContact& c : forces.contacts)
          c.force = contact_force(c, domains[static_cast<std::size_t>(c.domain)], sys.solution, ctx.h);
      });
  return {};
}

}  // namespace quilt
