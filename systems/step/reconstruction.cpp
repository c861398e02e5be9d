#include "systems/step/reconstruction.hpp"

#include "quilt/engine/util/parallel.hpp"

namespace quilt {

void reconstruct_body(Registry& registry, const SubspaceModel& model, const std::vector<int>* vertices,
                      FullSpaceState& state) {
  thread_local std::vector<DomainRef> scratch;
  // The loop below may run on OpenMP workers, whose own thread_local copy is empty: they must
  // read this thread's list, through a reference the lambda captures (naming the thread_local
  // inside the lambda segfaulted on armadillo_101k, the first body large enough to go parallel).
  std::vector<DomainRef>& domains = scratch;
  gather_domains(registry, model, *model.partition, domains);
  const VecX& rest = model.assembly->rest_x;
  const PartitionData& part = *model.partition;
  auto one = [&](int body_vertex) {
    const int v = model.runtime_vertex.empty() ? body_vertex : model.runtime_vertex[body_vertex];
    const DomainRef& d = domains[part.domain_of_vertex[v]];
    const int k = part.local_index[v];
    const auto Uk = d.basis->U.middleRows<3>(3 * k);
    const Vec3 rl = d.frame->R * (rest_local(rest, *d.info, v) + Uk * d.reduced->q);
    state.x.segment<3>(3 * body_vertex) = d.frame->c + rl;
    state.v.segment<3>(3 * body_vertex) = d.frame->R * (Uk * d.reduced->qd) + d.frame->v + d.frame->w.cross(rl);
  };
  if (vertices) {
    for (int v : *vertices) one(v);
  } else {
    const int n = static_cast<int>(state.x.size() / 3);
    for_each_index_static(n, n > 20000, one);
  }
}

StepStatus Reconstruction::run(Registry& registry, const StepContext&) {
  registry.view<SubspaceModel, FullSpaceState>().each([&](Entity, SubspaceModel& model, FullSpaceState& state) {
    reconstruct_body(registry, model, model.reconstruct == ReconstructMode::All ? nullptr : &model.read_vertices, state);
  });
  return {};
}

}  // namespace quilt
