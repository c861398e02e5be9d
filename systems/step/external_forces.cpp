#include "systems/step/external_forces.hpp"

#include "quilt/world_settings.hpp"
#include "systems/step/sleep.hpp"

namespace quilt {

StepStatus ExternalForces::run(Access<reads, writes> registry, const StepContext&) {
  const Vec3 g = registry.context<const WorldSettings>().gravity;
  registry.view<const Body, const FemModel, UserForces, StepForces>(kAwakeOnly).each(
      [&](Entity, const Body& body, const FemModel& fem, UserForces& user, StepForces& out) {
        out.point.swap(user.pending);
        user.pending.clear();
        // Subspace bodies take gravity per domain (m_i g) and the point forces through G_kᵀ:
        // no per-vertex vector is needed.
        if (body.method != BodyMethod::Full) return;
        const int n = static_cast<int>(fem.vertex_mass.size());
        out.external.resize(3 * n);
        for (int k = 0; k < n; ++k) out.external.segment<3>(3 * k) = fem.vertex_mass[k] * g;
        for (const auto& f : out.point) out.external.segment<3>(3 * f.vertex) += f.force;
      });
  return {};
}

}  // namespace quilt
