// Dense-block sparse Cholesky for small block-sparse SPD matrices (one diagonal block per
// domain, off-diagonal blocks between neighbouring domains). The elimination order follows the
// domain connectivity (paper §4.3): minimum degree on the block graph eliminates a tree of
// domains leaves-first, so it creates no new blocks; general graphs get the fill a symbolic
// elimination predicts, all of it allocated in analyze(). The same analysis also serves a block
// LU (factorize_lu / solve_lu) for matrices with the same block pattern that are not symmetric
// (the full tangent of the unified system): no pivoting across blocks, partial pivoting inside
// each diagonal block, which suits matrices dominated by a definite part (M̃ + h²K̃).
#pragma once
#include <cstdint>
#include <utility>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

/// Block structure of a symmetric matrix: block sizes (block i occupies rows
/// offset(i)..offset(i)+sizes[i]) and the structurally nonzero off-diagonal blocks (i, j),
/// i != j, either order, duplicates allowed. Pairs with i == j are ignored (the diagonal
/// blocks are always present).
struct BlockPattern {
  std::vector<int> sizes;
  std::vector<std::pair<int, int>> off_diagonal;
};

enum class BlockOrdering { Natural, MinimumDegree };

class BlockCholesky {
 public:
  /// Symbolic analysis: elimination order (MinimumDegree = greedy minimum degree on the block
  /// graph, degree counted in blocks, ties broken by lowest index, so a tree of blocks is
  /// eliminated leaves-first with zero fill) and the block pattern of L including fill.
  /// Preallocates everything factorize/solve need. Discards any previous factorization.
  void analyze(const BlockPattern& pattern, BlockOrdering ordering = BlockOrdering::MinimumDegree);

  /// Numeric LLᵀ of A (N×N dense storage in the ORIGINAL block order, both triangles; only
  /// blocks in the pattern are read, and of the diagonal blocks only the lower triangle —
  /// other entries are ignored even if nonzero or NaN). Returns false if A is not positive
  /// definite (a diagonal block's Cholesky fails) or produces a non-finite factor; solve()
  /// is then unavailable until a later factorize succeeds. Allocates nothing for blocks of
  /// up to 128 unknowns; above that Eigen's GEMM/TRSM take their workspace from the heap.
  bool factorize(const MatX& A);

  /// x = A⁻¹ b, in place, b in the original order. Allocates nothing: the substitutions run on
  /// b's own block segments, so no permuted copy or scratch is needed and solve() may be
  /// called concurrently on different vectors.
  void solve(VecX& b) const;

  /// Numeric block LU of A (N×N dense storage in the original order; every entry of the
  /// pattern's blocks is read, both triangles): A = L D U with L unit block-lower, D block
  /// diagonal (each block LU-factored with partial pivoting), U unit block-upper, in the
  /// analysed order. Returns false on a zero or non-finite pivot. Allocates nothing for blocks
  /// of up to 128 unknowns (as factorize).
  bool factorize_lu(const MatX& A);
  /// x = A⁻¹ b in place after factorize_lu; allocates nothing.
  void solve_lu(VecX& b) const;
  bool lu_factorized() const;

  int block_count() const;
  int dimension() const;                   ///< N
  const std::vector<int>& order() const;   ///< order()[k] = original block eliminated k-th
  int fill_blocks() const;                 ///< off-diagonal blocks of L that were zero in A (structural fill)
  std::int64_t factor_nonzeros() const;    ///< scalar entries stored in L's lower triangle (diagonal blocks: n(n+1)/2 each, off-diagonal: full)
  bool analyzed() const;
  bool factorized() const;                 ///< the last factorize() succeeded

 private:
  // One block column of L in elimination position p: the diagonal block stacked on top of
  // the off-diagonal blocks below it, so L_ik = A_ik L_kk⁻ᵀ is one triangular solve.
  struct Column {
    int block = 0;                 // original block index (order_[p])
    int size = 0;                  // rows of the diagonal block
    int offset = 0;                // first row of the block in the original order
    std::vector<int> rows;         // elimination positions of the blocks below, ascending
    std::vector<int> row_offset;   // first row of each of those blocks inside panel
    std::vector<char> in_a;        // block also in A's pattern (otherwise fill, starts at 0)
    MatX panel;                    // (size + Σ row sizes) × size
    // LU only: the blocks A_pb of the row to the right, transposed and stacked like the panel's
    // (rows 0..size unused), and the diagonal block's row interchanges.
    MatX upper;
    std::vector<int> pivots;
    int update_begin = 0, update_end = 0;  // range in updates_
  };
  // Right-looking update of a later column by the product of two blocks of column p.
  struct Update {
    int src_a = 0, src_b = 0;  // first rows of L_ap and L_bp inside column p's panel
    int rows_a = 0, rows_b = 0;
    int target = 0;            // elimination position of b
    int dst = 0;               // first row of block a inside target's panel
    bool diagonal = false;     // a == b: symmetric update of target's diagonal block
  };

  std::vector<int> sizes_;
  std::vector<int> offsets_;   // original order
  std::vector<int> order_;
  std::vector<Column> columns_;  // by elimination position
  std::vector<Update> updates_;
  int dimension_ = 0;
  int fill_blocks_ = 0;
  std::int64_t factor_nonzeros_ = 0;
  bool analyzed_ = false;
  bool factorized_ = false;
  bool lu_factorized_ = false;
};

}  // namespace quilt
