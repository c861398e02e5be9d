#include "systems/step/body_parallel.hpp"

#include <algorithm>

#include "quilt/components/cubature.hpp"

namespace quilt {

double body_step_cost(const SubspaceModel& model) {
  const CubatureData* cub = model.cubature.get();
  double cost = 0.0;
  for (std::size_t i = 0; i < model.domain_assembly.size(); ++i)
    cost += cub && i < cub->domain.size() && !cub->domain[i].elements.empty()
                ? static_cast<double>(cub->domain[i].elements.size())
                : static_cast<double>(model.domain_assembly[i]->tets.size());
  for (std::size_t g = 0; g < model.groups.size(); ++g)
    cost += cub && g < cub->group.size() && !cub->group[g].elements.empty()
                ? static_cast<double>(cub->group[g].elements.size())
                : static_cast<double>(model.groups[g].item_count());
  // The per-domain terms (inertia, assembly, the block solve) weigh in even without elements.
  return cost + 8.0 * static_cast<double>(model.dimension);
}

bool bodies_side_by_side(Access<Reads<SubspaceModel>, Writes<>> registry, const std::vector<Entity>& bodies,
                         BodyParallelism mode) {
  if (mode == BodyParallelism::Domains) return false;
  if (mode == BodyParallelism::Bodies) return true;
  const int threads = omp_get_max_threads();
  if (static_cast<int>(bodies.size()) < threads) return false;
  // Side by side only while no body is more than a thread's share: one large body among small
  // ones is better spread over its own domains.
  double total = 0.0, largest = 0.0;
  for (Entity e : bodies) {
    const double c = body_step_cost(registry.get<const SubspaceModel>(e));
    total += c;
    largest = std::max(largest, c);
  }
  return largest * threads <= total * 1.25;
}

}  // namespace quilt
