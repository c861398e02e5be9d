// Sparse symmetric positive-definite solver behind one interface: CHOLMOD (supernodal LLᵀ)
// or Eigen's SimplicialLDLT. The symbolic analysis is done once per sparsity pattern; each
// factorize() reuses it (full-space Newton refactors the same pattern every iteration).
#pragma once
#include <memory>
#include <string_view>

#include "engine/math/types.hpp"

namespace quilt {

enum class SparseBackend {
  Cholmod,        ///< SuiteSparse CHOLMOD supernodal LLᵀ (default: faster above ~5K dofs)
  SimplicialLdlt, ///< Eigen SimplicialLDLT with AMD ordering
};

std::string_view to_string(SparseBackend b);

class SparseCholesky {
 public:
  explicit SparseCholesky(SparseBackend backend = SparseBackend::Cholmod);
  ~SparseCholesky();
  SparseCholesky(SparseCholesky&&) noexcept;
  SparseCholesky& operator=(SparseCholesky&&) noexcept;

  /// Symbolic analysis of A's pattern (lower triangle and diagonal are read).
  void analyze(const SparseMat& A);
  /// Numeric factorization; analyzes first if the pattern is new. False if A is not SPD.
  bool factorize(const SparseMat& A);
  /// x = A⁻¹ b with the last successful factorization.
  VecX solve(const VecX& b) const;
  SparseBackend backend() const { return backend_; }
  /// Nonzeros of the factor (fill-in report), 0 if unknown.
  long factor_nonzeros() const;

 private:
  struct Impl;
  SparseBackend backend_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace quilt
