// The N × N pattern of a body's unified system (analyze_unified_system): dense blocks between
// subspace domains (and between a subspace and a full-space domain), column runs between
// full-space dofs. Every N × N pass of the assembly, the Newton iterations and the stability
// check goes through it, so none of them costs more than A's nonzeros; outside it every matrix
// of the system stays as zero as it was made.
#pragma once
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"

namespace quilt {

/// f(row0, rows, col0, cols) on every piece of the pattern, or once on the whole matrix
/// before the pattern is known.
template <class F>
void for_each_block(const SubspaceModel& model, const UnifiedSystem& sys, F&& f) {
  if (!sys.pattern_known) {
    f(0, model.dimension, 0, model.dimension);
    return;
  }
  for (const auto& [i, j] : sys.blocks) f(model.offset[i], model.size[i], model.offset[j], model.size[j]);
  for (const UnifiedSystem::ColumnRun& r : sys.sparse_runs) f(r.row, r.count, r.col, 1);
}

/// The same with the column runs given apart, as run(i, count): count entries from the
/// column-major index i of any of the system's N × N matrices. A pass over the octopus's 11.7K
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

/// y = M x for one of the system's N × N matrices (zero outside the pattern).
inline void pattern_product(const SubspaceModel& model, const UnifiedSystem& sys, const MatX& M, const VecX& x,
                            VecX& y) {
  y.setZero(model.dimension);
  if (!sys.pattern_known) {
    y.noalias() = M * x;
    return;
  }
  for (const auto& [i, j] : sys.blocks)
    y.segment(model.offset[i], model.size[i]).noalias() +=
        M.block(model.offset[i], model.offset[j], model.size[i], model.size[j]) * x.segment(model.offset[j], model.size[j]);
  for (const UnifiedSystem::ColumnRun& r : sys.sparse_runs) {
    const double xc = x[r.col];
    const double* m = &M(r.row, r.col);
    for (int k = 0; k < r.count; ++k) y[r.row + k] += m[k] * xc;
  }
}

}  // namespace quilt
