#include "quilt/engine/linalg/schur_cholesky.hpp"

#include <algorithm>
#include <set>

#include "quilt/engine/error.hpp"

namespace quilt {

void SchurCholesky::analyze(const SchurPattern& p) {
  sizes_ = p.dense.sizes;
  offsets_.assign(sizes_.size(), 0);
  leading_ = 0;
  for (std::size_t i = 0; i < sizes_.size(); ++i) offsets_[i] = leading_, leading_ += sizes_[i];
  trailing_size_ = static_cast<int>(p.sparse.rows());
  QUILT_ASSERT(p.sparse.rows() == p.sparse.cols(), "SchurCholesky: the trailing block must be square");

  std::set<std::pair<int, int>> original;
  for (int i = 0; i < static_cast<int>(sizes_.size()); ++i) original.insert({i, i});
  for (const auto& [a, b] : p.dense.off_diagonal)
    if (a != b) original.insert({a, b}), original.insert({b, a});
  copied_.assign(original.begin(), original.end());
  fill_.clear();
  BlockPattern bp = p.dense;
  std::vector<int> coupled = p.coupled;
  std::sort(coupled.begin(), coupled.end());
  coupled.erase(std::unique(coupled.begin(), coupled.end()), coupled.end());
  for (int a : coupled)
    for (int b : coupled) {
      if (a == b) continue;
      if (!original.count({a, b})) fill_.emplace_back(a, b);
      if (a < b) bp.off_diagonal.emplace_back(a, b);
    }
  block_.analyze(bp, BlockOrdering::MinimumDegree);
  coupled_cols_.clear();
  for (int a : coupled)
    for (int k = 0; k < sizes_[a]; ++k) coupled_cols_.push_back(offsets_[a] + k);

  trailing_ = p.sparse;
  trailing_.makeCompressed();
  sparse_.analyze(trailing_);
  S_.setZero(leading_, leading_);
  const int nc = static_cast<int>(coupled_cols_.size());
  B_.setZero(trailing_size_, nc);
  ZtZ_.setZero(nc, nc);
  xd_.setZero(leading_);
  bs_.setZero(trailing_size_);
  ys_.setZero(trailing_size_);
  analyzed_ = true;
}

bool SchurCholesky::factorize(const MatX& A) {
  QUILT_ASSERT(analyzed_ && A.rows() == dimension() && A.cols() == dimension(), "SchurCholesky::factorize: size");
  const int nd = leading_;
  for (int c = 0; c < trailing_.outerSize(); ++c)
    for (SparseMat::InnerIterator it(trailing_, c); it; ++it) it.valueRef() = A(nd + it.row(), nd + c);
  if (!sparse_.factorize_analysed(trailing_)) return false;
  for (std::size_t k = 0; k < coupled_cols_.size(); ++k) B_.col(k) = A.col(coupled_cols_[k]).tail(trailing_size_);
  sparse_.solve_lower(B_, Z_);
  // Zᵀ Z by column dot products, one triangle: Eigen's GEMM here would allocate its parallel
  // bookkeeping on every call, and for these few dozen columns it is no faster.
  const int nz = static_cast<int>(Z_.cols());
  for (int j = 0; j < nz; ++j)
    for (int i = j; i < nz; ++i) ZtZ_(i, j) = ZtZ_(j, i) = Z_.col(i).dot(Z_.col(j));
  for (const auto& [a, b] : copied_) S_.block(offsets_[a], offsets_[b], sizes_[a], sizes_[b]) =
      A.block(offsets_[a], offsets_[b], sizes_[a], sizes_[b]);
  for (const auto& [a, b] : fill_) S_.block(offsets_[a], offsets_[b], sizes_[a], sizes_[b]).setZero();
  const int nc = static_cast<int>(coupled_cols_.size());
  for (int j = 0; j < nc; ++j)
    for (int i = 0; i < nc; ++i) S_(coupled_cols_[i], coupled_cols_[j]) -= ZtZ_(i, j);
  return block_.factorize(S_);
}

void SchurCholesky::solve(VecX& b) {
  QUILT_ASSERT(b.size() == dimension(), "SchurCholesky::solve: size");
  const int nd = leading_, nc = static_cast<int>(coupled_cols_.size());
  // y = A_ss⁻¹ b_s; x_d = S⁻¹ (b_d − A_ds y); x_s = A_ss⁻¹ (b_s − A_sd x_d).
  bs_ = b.tail(trailing_size_);
  sparse_.solve_reusing(bs_, ys_);
  xd_ = b.head(nd);
  for (int k = 0; k < nc; ++k) xd_[coupled_cols_[k]] -= B_.col(k).dot(ys_);
  block_.solve(xd_);
  for (int k = 0; k < nc; ++k) bs_.noalias() -= xd_[coupled_cols_[k]] * B_.col(k);
  sparse_.solve_reusing(bs_, ys_);
  b.head(nd) = xd_;
  b.tail(trailing_size_) = ys_;
}

}  // namespace quilt
