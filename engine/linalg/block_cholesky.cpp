#include "quilt/engine/linalg/block_cholesky.hpp"

#include <algorithm>
#include <cmath>
#include <iterator>

#include <Eigen/Cholesky>

#include "quilt/engine/error.hpp"

#ifdef _OPENMP
#include <omp.h>
#endif

namespace quilt {

namespace {
// Eigen splits every product above ~1e5 flops (one 50×50×50 block product) across OpenMP
// threads, forking a team and heap-allocating the packing buffers on each call: no measurable
// gain at these block sizes, and it breaks "factorize allocates nothing". Unless someone calls
// Eigen::setNbThreads(), Eigen takes its thread count from the calling thread's OpenMP ICV, so
// lowering that ICV for the duration of factorize() affects no other thread.
class SerialEigenProducts {
 public:
#ifdef _OPENMP
  SerialEigenProducts() : saved_(omp_get_max_threads()) { omp_set_num_threads(1); }
  ~SerialEigenProducts() { omp_set_num_threads(saved_); }

 private:
  int saved_;
#endif
};
}  // namespace

void BlockCholesky::analyze(const BlockPattern& pattern, BlockOrdering ordering) {
  const int nb = static_cast<int>(pattern.sizes.size());
  sizes_ = pattern.sizes;
  offsets_.assign(nb, 0);
  dimension_ = 0;
  for (int i = 0; i < nb; ++i) {
    QUILT_ASSERT(sizes_[i] >= 0, "BlockPattern: negative block size");
    offsets_[i] = dimension_;
    dimension_ += sizes_[i];
  }

  std::vector<std::vector<int>> adjacency(nb);
  for (const auto& [i, j] : pattern.off_diagonal) {
    QUILT_ASSERT(0 <= i && i < nb && 0 <= j && j < nb, "BlockPattern: block index out of range");
    if (i == j) continue;
    adjacency[i].push_back(j);
    adjacency[j].push_back(i);
  }
  for (auto& a : adjacency) {
    std::sort(a.begin(), a.end());
    a.erase(std::unique(a.begin(), a.end()), a.end());
  }

  // Symbolic elimination on the block graph: removing a block joins its remaining neighbours
  // into a clique, and those neighbours are exactly the blocks of its column of L. The same
  // simulation both chooses the minimum-degree order and yields L's structure with fill.
  std::vector<std::vector<int>> graph = adjacency;
  std::vector<std::vector<int>> clique_of(nb);  // neighbours of v when v was eliminated
  std::vector<char> eliminated(nb, 0);
  std::vector<int> merged;
  order_.clear();
  order_.reserve(nb);
  for (int k = 0; k < nb; ++k) {
    int v = k;
    if (ordering == BlockOrdering::MinimumDegree) {
      v = -1;
      // Strict < keeps the lowest index among equal degrees, which makes the order
      // reproducible and, on a path, equal to the natural one.
      for (int u = 0; u < nb; ++u)
        if (!eliminated[u] && (v < 0 || graph[u].size() < graph[v].size())) v = u;
    }
    eliminated[v] = 1;
    order_.push_back(v);
    const std::vector<int>& clique = graph[v];
    for (int u : clique) {
      merged.clear();
      std::set_union(graph[u].begin(), graph[u].end(), clique.begin(), clique.end(),
                     std::back_inserter(merged));
      merged.erase(std::remove_if(merged.begin(), merged.end(),
                                  [&](int x) { return x == u || x == v; }),
                   merged.end());
      graph[u].swap(merged);
    }
    clique_of[v] = std::move(graph[v]);
    graph[v].clear();
  }

  std::vector<int> position(nb);
  for (int p = 0; p < nb; ++p) position[order_[p]] = p;

  columns_.assign(nb, Column{});
  fill_blocks_ = 0;
  factor_nonzeros_ = 0;
  for (int p = 0; p < nb; ++p) {
    Column& c = columns_[p];
    c.block = order_[p];
    c.size = sizes_[c.block];
    c.offset = offsets_[c.block];
    for (int u : clique_of[c.block]) c.rows.push_back(position[u]);
    std::sort(c.rows.begin(), c.rows.end());
    int height = c.size;
    for (int q : c.rows) {
      const int u = order_[q];
      c.row_offset.push_back(height);
      height += sizes_[u];
      const bool in_a = std::binary_search(adjacency[c.block].begin(), adjacency[c.block].end(), u);
      c.in_a.push_back(in_a ? 1 : 0);
      if (!in_a) ++fill_blocks_;
    }
    // Zeroed so that the upper triangle of the diagonal block, which is never written, holds
    // no stale values.
    c.panel.setZero(height, c.size);
    c.upper.setZero(height, c.size);
    c.pivots.assign(static_cast<std::size_t>(c.size), 0);
    factor_nonzeros_ += static_cast<std::int64_t>(c.size) * (c.size + 1) / 2 +
                        static_cast<std::int64_t>(height - c.size) * c.size;
  }

  // The update targets are resolved here so that factorize() does no searching; the
  // elimination-graph closure guarantees every target block exists in L.
  updates_.clear();
  for (int p = 0; p < nb; ++p) {
    Column& c = columns_[p];
    c.update_begin = static_cast<int>(updates_.size());
    for (std::size_t bi = 0; bi < c.rows.size(); ++bi) {
      const Column& target = columns_[c.rows[bi]];
      for (std::size_t ai = bi; ai < c.rows.size(); ++ai) {
        Update up;
        up.src_a = c.row_offset[ai];
        up.src_b = c.row_offset[bi];
        up.rows_a = columns_[c.rows[ai]].size;
        up.rows_b = target.size;
        up.target = c.rows[bi];
        up.diagonal = ai == bi;
        if (!up.diagonal) {
          const auto it = std::lower_bound(target.rows.begin(), target.rows.end(), c.rows[ai]);
          QUILT_ASSERT(it != target.rows.end() && *it == c.rows[ai],
                       "BlockCholesky: update target missing from the symbolic factor");
          up.dst = target.row_offset[static_cast<std::size_t>(it - target.rows.begin())];
        }
        if (up.rows_a > 0 && up.rows_b > 0 && c.size > 0) updates_.push_back(up);
      }
    }
    c.update_end = static_cast<int>(updates_.size());
  }

  analyzed_ = true;
  factorized_ = false;
  lu_factorized_ = false;
}

bool BlockCholesky::factorize(const MatX& A) {
  QUILT_ASSERT(analyzed_, "BlockCholesky::factorize before analyze");
  QUILT_ASSERT(A.rows() == dimension_ && A.cols() == dimension_,
               "BlockCholesky::factorize: matrix size differs from the analysed pattern");
  factorized_ = false;
  [[maybe_unused]] const SerialEigenProducts serial;

  // Every panel is reloaded in full before any update, since right-looking updates write
  // into columns that have not been reached yet.
  for (Column& c : columns_) {
    c.panel.topRows(c.size).triangularView<Eigen::Lower>() =
        A.block(c.offset, c.offset, c.size, c.size);
    for (std::size_t r = 0; r < c.rows.size(); ++r) {
      const Column& row = columns_[c.rows[r]];
      auto dst = c.panel.middleRows(c.row_offset[r], row.size);
      if (c.in_a[r])
        dst = A.block(row.offset, c.offset, row.size, c.size);
      else
        dst.setZero();
    }
  }

  for (Column& c : columns_) {
    auto diag = c.panel.topRows(c.size);
    Eigen::LLT<Eigen::Ref<MatX>, Eigen::Lower> llt(diag);
    // LLT only rejects pivots <= 0; a NaN pivot passes that test. Every entry of L feeds its
    // row's diagonal pivot, so checking the pivots catches any non-finite value in L.
    if (llt.info() != Eigen::Success || !diag.diagonal().allFinite()) return false;
    // One solve per block rather than one over the whole panel: Eigen's TRSM takes its
    // workspace from the heap once the panel outgrows the stack limit (128 KiB), which a
    // well-connected domain of 50 unknowns already does.
    const auto lkk_t = diag.triangularView<Eigen::Lower>().transpose();
    for (std::size_t r = 0; r < c.rows.size(); ++r)
      lkk_t.solveInPlace<Eigen::OnTheRight>(
          c.panel.middleRows(c.row_offset[r], columns_[c.rows[r]].size));

    for (int u = c.update_begin; u < c.update_end; ++u) {
      const Update& up = updates_[u];
      MatX& target = columns_[up.target].panel;
      const auto lb = c.panel.middleRows(up.src_b, up.rows_b);
      // Only the lower triangle of a diagonal block is ever read, so SYRK halves that work.
      if (up.diagonal)
        target.topRows(up.rows_b).selfadjointView<Eigen::Lower>().rankUpdate(lb, -1.0);
      else
        target.middleRows(up.dst, up.rows_a).noalias() -=
            c.panel.middleRows(up.src_a, up.rows_a) * lb.transpose();
    }
  }
  factorized_ = true;
  return true;
}

void BlockCholesky::solve(VecX& b) const {
  QUILT_ASSERT(factorized_, "BlockCholesky::solve without a successful factorize");
  QUILT_ASSERT(b.size() == dimension_, "BlockCholesky::solve: vector size differs from N");
  // The elimination order only permutes whole blocks, so the substitutions can visit the
  // columns in that order while addressing each block at its original rows: no permuted copy
  // of b, hence no scratch vector.
  for (const Column& c : columns_) {
    auto x = b.segment(c.offset, c.size);
    c.panel.topRows(c.size).triangularView<Eigen::Lower>().solveInPlace(x);
    for (std::size_t r = 0; r < c.rows.size(); ++r) {
      const Column& row = columns_[c.rows[r]];
      b.segment(row.offset, row.size).noalias() -= c.panel.middleRows(c.row_offset[r], row.size) * x;
    }
  }
  for (auto it = columns_.rbegin(); it != columns_.rend(); ++it) {
    const Column& c = *it;
    auto x = b.segment(c.offset, c.size);
    for (std::size_t r = 0; r < c.rows.size(); ++r) {
      const Column& row = columns_[c.rows[r]];
      x.noalias() -=
          c.panel.middleRows(c.row_offset[r], row.size).transpose() * b.segment(row.offset, row.size);
    }
    c.panel.topRows(c.size).triangularView<Eigen::Lower>().transpose().solveInPlace(x);
  }
}

namespace {

// In-place LU with partial pivoting of a small dense block, P M = L U (L unit lower, U upper,
// both in M); pivots[k] is the row swapped with row k at step k. Hand-written rather than
// Eigen's PartialPivLU, whose compute() and rcond() allocate on every call.
bool lu_in_place(Eigen::Ref<MatX> M, std::vector<int>& pivots) {
  const Eigen::Index n = M.rows();
  for (Eigen::Index k = 0; k < n; ++k) {
    Eigen::Index p = k;
    M.col(k).tail(n - k).cwiseAbs().maxCoeff(&p);
    p += k;
    pivots[static_cast<std::size_t>(k)] = static_cast<int>(p);
    const double pivot = M(p, k);
    if (!(std::abs(pivot) > 0.0) || !std::isfinite(pivot)) return false;
    if (p != k) M.row(k).swap(M.row(p));
    M.col(k).tail(n - k - 1) /= M(k, k);
    M.bottomRightCorner(n - k - 1, n - k - 1).noalias() -= M.col(k).tail(n - k - 1) * M.row(k).tail(n - k - 1);
  }
  return true;
}

// x ← M⁻¹ x from lu_in_place's factors.
void lu_solve_in_place(const Eigen::Ref<const MatX>& LU, const std::vector<int>& pivots, Eigen::Ref<VecX> x) {
  for (Eigen::Index k = 0; k < x.size(); ++k) {
    const int p = pivots[static_cast<std::size_t>(k)];
    if (p != k) std::swap(x[k], x[p]);
  }
  LU.triangularView<Eigen::UnitLower>().solveInPlace(x);
  LU.triangularView<Eigen::Upper>().solveInPlace(x);
}

// X ← X M⁻¹: X (Pᵀ L U) = A, so Y = X Pᵀ solves Y L U = A and X = Y P.
void lu_solve_right(const Eigen::Ref<const MatX>& LU, const std::vector<int>& pivots, Eigen::Ref<MatX> X) {
  LU.triangularView<Eigen::Upper>().solveInPlace<Eigen::OnTheRight>(X);
  LU.triangularView<Eigen::UnitLower>().solveInPlace<Eigen::OnTheRight>(X);
  for (Eigen::Index k = X.cols() - 1; k >= 0; --k) {
    const int p = pivots[static_cast<std::size_t>(k)];
    if (p != k) X.col(k).swap(X.col(p));
  }
}

}  // namespace

bool BlockCholesky::factorize_lu(const MatX& A) {
  QUILT_ASSERT(analyzed_, "BlockCholesky::factorize_lu before analyze");
  QUILT_ASSERT(A.rows() == dimension_ && A.cols() == dimension_,
               "BlockCholesky::factorize_lu: matrix size differs from the analysed pattern");
  lu_factorized_ = false;
  [[maybe_unused]] const SerialEigenProducts serial;
  // Column p holds, below its diagonal block, L's blocks A_ap (then A_ap D_pp⁻¹) and, in
  // `upper`, the transposed row blocks A_pbᵀ, for the blocks a, b eliminated after p.
  for (Column& c : columns_) {
    c.panel.topRows(c.size) = A.block(c.offset, c.offset, c.size, c.size);
    for (std::size_t r = 0; r < c.rows.size(); ++r) {
      const Column& row = columns_[c.rows[r]];
      auto lower = c.panel.middleRows(c.row_offset[r], row.size);
      auto upper = c.upper.middleRows(c.row_offset[r], row.size);
      if (c.in_a[r]) {
        lower = A.block(row.offset, c.offset, row.size, c.size);
        upper = A.block(c.offset, row.offset, c.size, row.size).transpose();
      } else {
        lower.setZero();
        upper.setZero();
      }
    }
  }
  for (Column& c : columns_) {
    auto diag = c.panel.topRows(c.size);
    if (!lu_in_place(diag, c.pivots)) return false;
    for (std::size_t r = 0; r < c.rows.size(); ++r)
      lu_solve_right(diag, c.pivots, c.panel.middleRows(c.row_offset[r], columns_[c.rows[r]].size));
    // S_ab −= L_ap A_pb for every pair a, b after p: the lower block (a, b) sits in column b's
    // panel and the upper one (b, a) transposed in column b's `upper`, at the same rows.
    for (int u = c.update_begin; u < c.update_end; ++u) {
      const Update& up = updates_[u];
      Column& target = columns_[up.target];
      const auto Lb = c.panel.middleRows(up.src_b, up.rows_b);
      const auto Rb = c.upper.middleRows(up.src_b, up.rows_b);
      if (up.diagonal) {
        target.panel.topRows(up.rows_b).noalias() -= Lb * Rb.transpose();
        continue;
      }
      const auto La = c.panel.middleRows(up.src_a, up.rows_a);
      const auto Ra = c.upper.middleRows(up.src_a, up.rows_a);
      target.panel.middleRows(up.dst, up.rows_a).noalias() -= La * Rb.transpose();
      target.upper.middleRows(up.dst, up.rows_a).noalias() -= Ra * Lb.transpose();
    }
  }
  for (const Column& c : columns_)
    if (!c.panel.allFinite() || !c.upper.allFinite()) return false;
  lu_factorized_ = true;
  return true;
}

void BlockCholesky::solve_lu(VecX& b) const {
  QUILT_ASSERT(lu_factorized_, "BlockCholesky::solve_lu without a successful factorize_lu");
  QUILT_ASSERT(b.size() == dimension_, "BlockCholesky::solve_lu: vector size differs from N");
  for (const Column& c : columns_) {
    const auto y = b.segment(c.offset, c.size);
    for (std::size_t r = 0; r < c.rows.size(); ++r) {
      const Column& row = columns_[c.rows[r]];
      b.segment(row.offset, row.size).noalias() -= c.panel.middleRows(c.row_offset[r], row.size) * y;
    }
  }
  for (auto it = columns_.rbegin(); it != columns_.rend(); ++it) {
    const Column& c = *it;
    auto x = b.segment(c.offset, c.size);
    for (std::size_t r = 0; r < c.rows.size(); ++r) {
      const Column& row = columns_[c.rows[r]];
      x.noalias() -= c.upper.middleRows(c.row_offset[r], row.size).transpose() * b.segment(row.offset, row.size);
    }
    lu_solve_in_place(c.panel.topRows(c.size), c.pivots, x);
  }
}

bool BlockCholesky::lu_factorized() const { return lu_factorized_; }

int BlockCholesky::block_count() const { return static_cast<int>(sizes_.size()); }
int BlockCholesky::dimension() const { return dimension_; }
const std::vector<int>& BlockCholesky::order() const { return order_; }
int BlockCholesky::fill_blocks() const { return fill_blocks_; }
std::int64_t BlockCholesky::factor_nonzeros() const { return factor_nonzeros_; }
bool BlockCholesky::analyzed() const { return analyzed_; }
bool BlockCholesky::factorized() const { return factorized_; }

}  // namespace quilt
