// Sparse symmetric positive-definite solver behind one interface: CHOLMOD (supernodal LLᵀ)
// or Eigen's SimplicialLDLT. The symbolic analysis is done once per sparsity pattern; each
// factorize() reuses it (full-space Newton refactors the same pattern every iteration).
// With LDLᵀ a refactorization allocates nothing: the fill-reducing permutation of A's values
// goes through a map built at analysis instead of Eigen's own permuted copy, which allocates a
// matrix per factorization (the full-space step's 27 allocations per step, issue 14). CHOLMOD
// allocates inside SuiteSparse (the supernodal numeric factorization's update matrix and, for a
// lower-stored A, a transpose per call), so the bodies it serves (≥ kAutoCholmodDofs, or a
// large full-space domain) still allocate per step.
#pragma once
#include <memory>
#include <string_view>

#include "quilt/engine/math/types.hpp"

namespace quilt {

enum class SparseBackend {
  /// The faster of the two by size, from `quilt bench full` on this project's 2-core machines
  /// (OMP_WAIT_POLICY=passive): LDLᵀ below kAutoCholmodDofs, CHOLMOD from there on.
  /// Measured ms/step: mat40x40 (9.6K dofs) LDLᵀ 261 vs CHOLMOD 340, simple_bridge (12K dofs)
  /// 158 vs 240; armadillo_101k (61K dofs) CHOLMOD 2.8 s while LDLᵀ did not finish 12 steps
  /// in 600 s (factorization alone: 6× the CPU time of CHOLMOD).
  Auto,
  Cholmod,        ///< SuiteSparse CHOLMOD supernodal LLᵀ
  SimplicialLdlt, ///< Eigen SimplicialLDLT with AMD ordering
};

/// Auto switches to CHOLMOD at this many unknowns (between the measured 12K and 61K points).
inline constexpr long kAutoCholmodDofs = 30000;

std::string_view to_string(SparseBackend b);

class SparseCholesky {
 public:
  explicit SparseCholesky(SparseBackend backend = SparseBackend::Auto);
  ~SparseCholesky();
  SparseCholesky(SparseCholesky&&) noexcept;
  SparseCholesky& operator=(SparseCholesky&&) noexcept;

  /// Symbolic analysis of A's pattern (lower triangle and diagonal are read).
  void analyze(const SparseMat& A);
  /// Numeric factorization; analyzes first if the pattern is new. False if A is not SPD.
  bool factorize(const SparseMat& A);
  /// x = A⁻¹ b with the last successful factorization.
  VecX solve(const VecX& b) const;
  /// The same into x (sized like b), allocating nothing with the LDLᵀ backend once x has its
  /// size; CHOLMOD allocates its result inside SuiteSparse.
  void solve(const VecX& b, VecX& x) const;
  /// factorize() of a matrix whose pattern the caller guarantees is the analysed one: no hash
  /// of the pattern (0.3 ms a step on a 200K-entry pattern).
  bool factorize_analysed(const SparseMat& A);
  /// The half solve a Schur complement needs, Bᵀ A⁻¹ B = Zᵀ Z for B and Z n × k: Z = L⁻¹ P B
  /// with CHOLMOD (P A Pᵀ = L Lᵀ, through SuiteSparse workspace kept across calls), Z =
  /// D^(-1/2) L⁻¹ P B with LDLᵀ (P A Pᵀ = L D Lᵀ, D > 0 after a successful factorize).
  void solve_lower(const MatX& B, MatX& Z);
  /// x = A⁻¹ b (b and x may not alias), allocating nothing once x has its size.
  void solve_reusing(const VecX& b, VecX& x);
  /// The backend in use (Auto resolves at the first analyze()).
  SparseBackend backend() const { return backend_; }
  /// Nonzeros of the factor (fill-in report), 0 if unknown.
  long factor_nonzeros() const;

 private:
  bool numeric(const SparseMat& A);
  struct Impl;
  SparseBackend backend_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace quilt
