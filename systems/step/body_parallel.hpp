// Bodies side by side (issue 15, many bodies): a stage's per-body work runs one body per
// thread when that beats spreading each body over its domains. Sixteen hammocks of five
// domains give each stage sixteen fork-joins of five uneven items when spread inside the
// bodies, one of sixteen even items when spread across them. Which thread runs a body does
// not change its arithmetic (its own loops then run serially, in the same order, and every
// inner parallel loop writes disjoint results), so either way gives the same bits.
#pragma once
#include <omp.h>

#include <vector>

#include "quilt/components/sleep.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/access.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/step_status.hpp"
#include "quilt/engine/util/parallel.hpp"
#include "quilt/world_settings.hpp"

namespace quilt {

/// Elements a step of `model` evaluates (its rules' elements, or all of them), the measure of
/// a body's share of the step.
double body_step_cost(const SubspaceModel& model);

/// Whether `bodies` (entities with a SubspaceModel) run side by side under `mode` at this
/// thread count.
bool bodies_side_by_side(Access<Reads<SubspaceModel>, Writes<>> registry, const std::vector<Entity>& bodies,
                         BodyParallelism mode);

/// f(entity, const SubspaceModel&, C&...) → StepStatus for every awake body in domains (no
/// Asleep) that also holds every C (`const C` for a read), side by side when bodies_side_by_side() says so, one after another otherwise; the
/// statuses merged in body order (the first failure's message wins, as in a serial loop).
/// `side_by_side_ok` lets a stage keep bodies serial for a step (e.g. while one is in contact,
/// since the Bullet queries are not known to be thread-safe).
template <class... C, class A, class F>
StepStatus for_each_body_in_domains(A registry, F&& f, bool side_by_side_ok = true) {
  // Per-thread lists grown once: a warm step allocates nothing. The workers read this
  // thread's lists through the references (a thread_local named inside the lambda would be
  // the worker's own, empty one).
  thread_local std::vector<Entity> list;
  thread_local std::vector<StepStatus> results;
  std::vector<Entity>& bodies = list;
  std::vector<StepStatus>& statuses = results;
  bodies.clear();
  registry.template view<const SubspaceModel, C...>(Exclude<Asleep>{}).each(
      [&](Entity e, const SubspaceModel&, C&...) { bodies.push_back(e); });
  const int n = static_cast<int>(bodies.size());
  if (statuses.size() < bodies.size()) statuses.resize(bodies.size());
  const WorldSettings* settings = registry.template try_context<const WorldSettings>();
  const bool across = side_by_side_ok && n > 1 &&
                      bodies_side_by_side(registry, bodies, settings ? settings->parallel : BodyParallelism::Auto);
  for_each_index_dynamic(n, across, [&](int i) {
    const Entity e = bodies[static_cast<std::size_t>(i)];
    statuses[static_cast<std::size_t>(i)] =
        f(e, registry.template get<const SubspaceModel>(e), registry.template get<C>(e)...);
  });
  StepStatus status;
  for (int i = 0; i < n; ++i) {
    StepStatus& s = statuses[static_cast<std::size_t>(i)];
    status.merge(s);
    s.flags = 0;
    s.message.clear();
  }
  return status;
}

}  // namespace quilt
