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
    // A vertex's rows of U, contiguous in the row-major copy (r strided cache lines otherwise).
    Vec3 u, ud;
    if (d.rows) {
      const auto Uk = d.rows->middleRows<3>(3 * k);
      u.noalias() = Uk * d.reduced->q;
      ud.noalias() = Uk * d.reduced->qd;
    } else {
      const auto Uk = d.basis->U.middleRows<3>(3 * k);
      u.noalias() = Uk * d.reduced->q;
      ud.noalias() = Uk * d.reduced->qd;
    }
    const Vec3 rl = d.frame->R * (rest_local(rest, *d.info, v) + u);
    state.x.segment<3>(3 * body_vertex) = d.frame->c + rl;
    state.v.segment<3>(3 * body_vertex) = d.frame->R * ud + d.frame->v + d.frame->w.cross(rl);
  };
  // Each vertex is written by itself alone: the same bits at any thread count. Large lists (a
  // 100K-tet body's render surface is ~10K vertices) go parallel.
  if (vertices) {
    const int n = static_cast<int>(vertices->size());
    for_each_index_static(n, n > 4000, [&](int i) { one((*vertices)[i]); });
  } else {
    const int n = static_cast<int>(state.x.size() / 3);
    for_each_index_static(n, n > 4000, one);
  }
}

StepStatus Reconstruction::run(Registry& registry, const StepContext&) {
  registry.view<SubspaceModel, FullSpaceState>().each([&](Entity, SubspaceModel& model, FullSpaceState& state) {
    reconstruct_body(registry, model, model.reconstruct == ReconstructMode::All ? nullptr : &model.read_vertices, state);
  });
  return {};
}

}  // namespace quilt
