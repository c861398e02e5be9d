// The N × N pattern of a body's unified system (analyze_unified_system): dense blocks between
// subspace domains (and between a subspace and a full-space domain), column runs between
// full-space dofs. Every N × N pass of the assembly, the Newton iterations and the stability
// check goes through it, so none of them costs more than A's nonzeros; outside it every matrix
// of the system stays as zero as it was made.
#pragma once
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"

namespace quilt {

/// f(row0, rows, col0, cols) on every dense block of the pattern and run(i, count) on every
/// column run (count entries from the column-major index i of any of the system's N × N
/// matrices); once block(0, N, 0, N) before the pattern is known. A pass over the octopus's 11.7K
/// runs through 3-row Eigen blocks cost about 0.6 ms; a plain loop over them a tenth of that.
template <class Block, class Run>
void for_each_piece(const SubspaceModel& model, const UnifiedSystem& sys, Block&& block, Run&& run) {
  if (!sys.pattern_known) {
    block(0, model.dimension, 0, model.dimension);
    return;
  }
  for (const auto& [i, j] : sys.blocks) block(model.offset[i], model.size[i], model.offset[j], model.size[j]);
  const Eigen::Index n = model.dimension;
  for (const UnifiedSystem::ColumnRun& r : sys.sparse_runs) run(r.row + r.col * n, r.count);
}

/// f(row0, rows, col0, cols) on every piece of the pattern, a run as a one-column block.
template <class F>
void for_each_block(const SubspaceModel& model, const UnifiedSystem& sys, F&& f) {
  const Eigen::Index n = model.dimension;
  for_each_piece(model, sys, f, [&](Eigen::Index i, int count) {
    f(static_cast<int>(i % n), count, static_cast<int>(i / n), 1);
  });
}

/// y = M x for one of the system's N × N matrices (zero outside the pattern).
inline void pattern_product(const SubspaceModel& model, const UnifiedSystem& sys, const MatX& M, const VecX& x,
                            VecX& y) {
  y.setZero(model.dimension);
  const Eigen::Index n = model.dimension;
  for_each_piece(
      model, sys,
      [&](int r0, int nr, int c0, int nc) { y.segment(r0, nr).noalias() += M.block(r0, c0, nr, nc) * x.segment(c0, nc); },
      [&](Eigen::Index i, int count) {
        const double xc = x[i / n];
        const double* m = M.data() + i;
        double* out = y.data() + i % n;
        for (int k = 0; k < count; ++k) out[k] += m[k] * xc;
      });
}

}  // namespace quilt
