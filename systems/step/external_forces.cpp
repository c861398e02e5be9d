#include "systems/step/external_forces.hpp"

#include "quilt/world_settings.hpp"

namespace quilt {

StepStatus ExternalForces::run(Registry& registry, const StepContext&) {
  const Vec3 g = registry.context<WorldSettings>().gravity;
  registry.view<FemModel, UserForces, StepForces>().each(
      [&](Entity, FemModel& fem, UserForces& user, StepForces& out) {
        const int n = static_cast<int>(fem.vertex_mass.size());
        out.external.resize(3 * n);
        for (int k = 0; k < n; ++k) out.external.segment<3>(3 * k) = fem.vertex_mass[k] * g;
        for (const auto& f : user.pending) out.external.segment<3>(3 * f.vertex) += f.force;
        user.pending.clear();
      });
  return {};
}

}  // namespace quilt
