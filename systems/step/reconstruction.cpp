#include "systems/step/reconstruction.hpp"
#include "systems/step/body_parallel.hpp"

#include "quilt/engine/util/parallel.hpp"
#include "systems/step/fixed_modes.hpp"

namespace quilt {

void reconstruct_body(DomainReads registry, const SubspaceModel& model, const std::vector<int>* vertices,
                      FullSpaceState& state) {
  thread_local std::vector<DomainRef> scratch;
  // The loop below may run on OpenMP workers, whose own thread_local copy is empty: they must
  // read this thread's list, through a reference the lambda captures (naming the thread_local
  // inside the lambda segfaulted on armadillo_101k, the first body large enough to go parallel).
  std::vector<DomainRef>& domains = scratch;
  gather_domains(registry, model, *model.partition, domains);
  const VecX& rest = model.assembly->rest_x;
  const PartitionData& part = *model.partition;
  // A full-space domain's vertex: U = M^(-1/2) on its free dofs, so its row of U has one entry
  // per dof (the dense row would be 3 × 3n).
  auto full_space = [&](const DomainRef& d, int v, int k, int body_vertex) {
    const DomainForces& f = *d.forces;
    Vec3 u = Vec3::Zero(), ud = Vec3::Zero();
    for (int a = 0; a < 3; ++a)
      if (const int c = f.dof_column[3 * k + a]; c >= 0) {
        u[a] = f.dof_scale[3 * k + a] * d.reduced->q[c];
        ud[a] = f.dof_scale[3 * k + a] * d.reduced->qd[c];
      }
    const Vec3 rl = d.frame->R * (rest_local(rest, *d.info, v) + u);
    state.x.segment<3>(3 * body_vertex) = d.frame->c + rl;
    state.v.segment<3>(3 * body_vertex) = d.frame->R * ud + d.frame->v + d.frame->w.cross(rl);
  };
  // The generic vertex: any domain's r, through the row-major copy when there is one.
  auto one = [&](int body_vertex) {
    const int v = model.runtime_vertex.empty() ? body_vertex : model.runtime_vertex[body_vertex];
    const DomainRef& d = domains[part.domain_of_vertex[v]];
    const int k = part.local_index[v];
    if (d.info->full_space && !d.forces->dof_column.empty()) {
      full_space(d, v, k, body_vertex);
      return;
    }
    Vec3 u, ud;
    if (d.rows) {
      // In 4-column blocks of fixed size: Eigen's 3 × r product at a runtime r ran at half the
      // compiled kernels' rate (the hammock as one domain, 3,200 vertices: 0.099 ms at 12
      // modes, 0.050 at 10, compiled).
      const double* Uk = d.rows->data() + 3 * static_cast<Eigen::Index>(k) * d.r;
      const double *q = d.reduced->q.data(), *qd = d.reduced->qd.data();
      using Block = Eigen::Matrix<double, 3, 4, Eigen::RowMajor>;
      using Vec4c = Eigen::Matrix<double, 4, 1>;
      u.setZero(), ud.setZero();
      int j = 0;
      for (; j + 4 <= d.r; j += 4) {
        const Eigen::Map<const Block, 0, Eigen::OuterStride<>> B(Uk + j, 3, 4, Eigen::OuterStride<>(d.r));
        u.noalias() += B * Eigen::Map<const Vec4c>(q + j);
        ud.noalias() += B * Eigen::Map<const Vec4c>(qd + j);
      }
      for (; j < d.r; ++j) {
        const Vec3 c(Uk[j], Uk[d.r + j], Uk[2 * d.r + j]);
        u += q[j] * c, ud += qd[j] * c;
      }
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
  const int n = vertices ? static_cast<int>(vertices->size()) : static_cast<int>(state.x.size() / 3);
  auto run = [&](auto&& vertex) {
    if (vertices)
      for_each_index_static(n, n > 4000, [&](int i) { vertex((*vertices)[i]); });
    else
      for_each_index_static(n, n > 4000, vertex);
  };
  // Every domain at one of the compiled r (the common case): a vertex's 3 × r rows, contiguous
  // (SubspaceModel::basis_rows), times q and q̇ at a fixed size.
  // Full-space domains aside (above).
  const DomainRef* first = nullptr;
  bool same_r = true;
  for (const DomainRef& d : domains) {
    if (d.info->full_space && !d.forces->dof_column.empty()) continue;
    if (!first) first = &d;
    same_r = same_r && d.rows && d.r == first->r;
  }
  if (first && same_r && with_fixed_modes(first->r, [&](auto R) {
        constexpr int r = decltype(R)::value;
        using Rows = Eigen::Matrix<double, 3, r, Eigen::RowMajor>;
        run([&](int body_vertex) {
          const int v = model.runtime_vertex.empty() ? body_vertex : model.runtime_vertex[body_vertex];
          const DomainRef& d = domains[part.domain_of_vertex[v]];
          if (d.info->full_space && !d.forces->dof_column.empty()) {
            full_space(d, v, part.local_index[v], body_vertex);
            return;
          }
          const Eigen::Map<const Rows> Uk(d.rows->data() + 3 * static_cast<Eigen::Index>(part.local_index[v]) * r);
          const Vec3 u = Uk * Eigen::Map<const Eigen::Matrix<double, r, 1>>(d.reduced->q.data());
          const Vec3 ud = Uk * Eigen::Map<const Eigen::Matrix<double, r, 1>>(d.reduced->qd.data());
          const Vec3 rl = d.frame->R * (rest_local(rest, *d.info, v) + u);
          state.x.segment<3>(3 * body_vertex) = d.frame->c + rl;
          state.v.segment<3>(3 * body_vertex) = d.frame->R * ud + d.frame->v + d.frame->w.cross(rl);
        });
      }))
    return;
  run(one);
}

StepStatus Reconstruction::run(Access<reads, writes> registry, const StepContext&) {
  return for_each_body_in_domains<FullSpaceState>(registry, [&](Entity, const SubspaceModel& model, FullSpaceState& state) {
    reconstruct_body(registry, model, model.reconstruct == ReconstructMode::All ? nullptr : &model.read_vertices, state);
    return StepStatus{};
  });
}

}  // namespace quilt
