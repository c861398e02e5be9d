#include "systems/world/spin_substeps.hpp"

#include <algorithm>
#include <cmath>

#include "quilt/components/sleep.hpp"
#include "quilt/components/subspace_model.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/momentum_correction.hpp"

namespace quilt {

int spin_substeps(Registry& registry, const std::vector<Entity>& bodies, double h, double max_turn,
                  std::vector<DomainRef>& domains) {
  if (!(max_turn > 0.0) || !(h > 0.0)) return 1;
  double turn = 0.0;
  for (Entity e : bodies) {
    const SubspaceModel* m = registry.try_get<SubspaceModel>(e);
    if (!m || m->common_motion == CommonMotion::None || registry.has<Asleep>(e)) continue;
    gather_domains(registry, *m, *m->partition, domains);
    turn = std::max(turn, h * body_motion(domains).w.norm());
  }
  if (!std::isfinite(turn)) return 1;  // the step's own checks report a non-finite state
  return std::clamp(static_cast<int>(std::ceil(turn / max_turn - 1e-12)), 1, kMaxSpinSubsteps);
}

}  // namespace quilt
