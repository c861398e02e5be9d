// A symmetric positive-definite matrix made of a few dense leading blocks (subspace domains)
// and a large sparse trailing block (full-space dofs), factored by eliminating the sparse
// block first (issue 17's Schur complement):
//   A = [A_dd A_ds; A_sd A_ss],   S = A_dd − A_ds A_ss⁻¹ A_sd = A_dd − Zᵀ Z,   Z = D^(-1/2) L⁻¹ P A_sd,
// with a sparse LDLᵀ of A_ss (P A_ss Pᵀ = L D Lᵀ, its symbolic analysis kept) and BlockCholesky
// on S, in which the leading blocks coupled to the sparse part gain blocks among themselves.
// Only the columns of those coupled blocks enter Z, so the sparse block is solved for a few
// dozen right-hand sides, never inverted. The sparse block goes to Eigen's simplicial LDLᵀ, not
// CHOLMOD: on the octopus's 1,146-dof arm layer its factorization took 1.4 ms against CHOLMOD
// supernodal's 2.5 (small supernodes), and the whole Schur factor + solve 3.1 ms against 4.1.
#pragma once
#include <utility>
#include <vector>

#include "quilt/engine/linalg/block_cholesky.hpp"
#include "quilt/engine/linalg/sparse_cholesky.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

struct SchurPattern {
  BlockPattern dense;          ///< the leading blocks and their off-diagonal pairs
  SparseMat sparse;            ///< pattern of the trailing block (both triangles, values unread)
  std::vector<int> coupled;    ///< leading blocks with entries in the trailing rows
};

class SchurCholesky {
 public:
  /// Symbolic analysis of both parts; allocates what factorize and solve need.
  void analyze(const SchurPattern& pattern);
  /// Numeric factorization of A (N × N dense storage, leading blocks first). Reads the leading
  /// pattern's blocks, the trailing pattern's entries and the trailing rows of the coupled
  /// blocks' columns. False if A_ss or S is not positive definite.
  bool factorize(const MatX& A);
  /// b ← A⁻¹ b after a successful factorize (two sparse solves and one block solve).
  void solve(VecX& b);
  bool analyzed() const { return analyzed_; }
  int dimension() const { return leading_ + trailing_size_; }
  int coupled_columns() const { return static_cast<int>(coupled_cols_.size()); }
  long sparse_factor_nonzeros() const { return sparse_.factor_nonzeros(); }
  long block_factor_nonzeros() const { return static_cast<long>(block_.factor_nonzeros()); }

 private:
  BlockCholesky block_;
  SparseCholesky sparse_{SparseBackend::SimplicialLdlt};
  SparseMat trailing_;               // A_ss, values copied per factorization
  std::vector<int> offsets_;         // of the leading blocks
  std::vector<int> sizes_;
  std::vector<std::pair<int, int>> copied_;   // leading block pairs read from A (incl. diagonal)
  std::vector<std::pair<int, int>> fill_;     // coupled pairs outside A's pattern (zero before the update)
  std::vector<int> coupled_cols_;    // leading columns of the coupled blocks, ascending
  MatX S_;                           // leading × leading, dense storage for block_
  MatX B_, Z_, ZtZ_;                 // A_sd on the coupled columns, L⁻¹ P B, Zᵀ Z
  VecX xd_, bs_, ys_;
  int leading_ = 0, trailing_size_ = 0;
  bool analyzed_ = false;
};

}  // namespace quilt
