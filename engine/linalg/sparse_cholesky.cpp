#include "quilt/engine/linalg/sparse_cholesky.hpp"

#include <Eigen/CholmodSupport>
#include <Eigen/SparseCholesky>

#include "quilt/engine/error.hpp"
#include "quilt/engine/util/hash.hpp"

namespace quilt {

std::string_view to_string(SparseBackend b) {
  switch (b) {
    case SparseBackend::Auto: return "auto";
    case SparseBackend::Cholmod: return "cholmod";
    case SparseBackend::SimplicialLdlt: return "ldlt";
  }
  return "?";
}

namespace {

// Eigen's SimplicialLDLT with a refactorization that reuses the permuted matrix: its own
// factorize() permutes A into a fresh matrix (and count vectors) every call.
class ReusingLdlt : public Eigen::SimplicialLDLT<SparseMat, Eigen::Lower> {
 public:
  void analyze(const SparseMat& A) {
    analyzePattern(A);
    // Where each lower-triangle value of A lands in P A Pᵀ (upper storage): found by permuting
    // a copy whose values are their own indices + 1, through Eigen's own permutation, once.
    SparseMat marked = A;
    for (Eigen::Index k = 0; k < marked.nonZeros(); ++k) marked.valuePtr()[k] = static_cast<double>(k + 1);
    permuted_.resize(A.rows(), A.cols());
    permuted_.template selfadjointView<Eigen::Upper>() = marked.template selfadjointView<Eigen::Lower>().twistedBy(m_P);
    permuted_.makeCompressed();
    map_.assign(static_cast<std::size_t>(A.nonZeros()), -1);
    for (Eigen::Index p = 0; p < permuted_.nonZeros(); ++p)
      map_[static_cast<std::size_t>(permuted_.valuePtr()[p]) - 1] = static_cast<int>(p);
  }
  void refactorize(const SparseMat& A) {
    const double* a = A.valuePtr();
    double* to = permuted_.valuePtr();
    for (std::size_t k = 0; k < map_.size(); ++k)
      if (map_[k] >= 0) to[map_[k]] = a[k];
    factorize_preordered<true>(permuted_);
  }
  // vectorD() returns D by value (a heap copy per call).
  bool positive_diagonal() const { return (m_diag.array() > 0.0).all(); }
  // x = Pᵀ L⁻ᵀ D⁻¹ L⁻¹ P b through a kept vector: Eigen's own solve permutes the result in place,
  // which allocates a mask.
  void solve_into(const VecX& b, VecX& x) const {
    work_.resize(b.size());
    work_.noalias() = permutationP() * b;
    matrixL().solveInPlace(work_);
    work_.array() /= m_diag.array();
    matrixU().solveInPlace(work_);
    x.resize(b.size());
    x.noalias() = permutationPinv() * work_;
  }

 private:
  mutable VecX work_;
  SparseMat permuted_;    // P A Pᵀ, upper triangle
  std::vector<int> map_;  // A's value index → permuted_'s (−1: upper-triangle entry of A, unread)
};

}  // namespace

struct SparseCholesky::Impl {
  Eigen::CholmodSupernodalLLT<SparseMat, Eigen::Lower> cholmod;
  ReusingLdlt ldlt;
  bool analyzed = false;
  std::uint64_t pattern = 0;  // hash of the analysed sparsity pattern
};

namespace {
std::uint64_t pattern_hash(const SparseMat& A) {
  Hasher h;
  h.value(A.rows()).value(A.nonZeros());
  h.bytes(A.outerIndexPtr(), sizeof(int) * (A.outerSize() + 1));
  h.bytes(A.innerIndexPtr(), sizeof(int) * A.nonZeros());
  return h.digest();
}
}  // namespace

SparseCholesky::SparseCholesky(SparseBackend backend)
    : backend_(backend), impl_(std::make_unique<Impl>()) {}
SparseCholesky::~SparseCholesky() = default;
SparseCholesky::SparseCholesky(SparseCholesky&&) noexcept = default;
SparseCholesky& SparseCholesky::operator=(SparseCholesky&&) noexcept = default;

void SparseCholesky::analyze(const SparseMat& A) {
  if (backend_ == SparseBackend::Auto)
    backend_ = A.rows() >= kAutoCholmodDofs ? SparseBackend::Cholmod : SparseBackend::SimplicialLdlt;
  if (backend_ == SparseBackend::Cholmod)
    impl_->cholmod.analyzePattern(A);
  else
    impl_->ldlt.analyze(A);
  impl_->analyzed = true;
  impl_->pattern = pattern_hash(A);
}

bool SparseCholesky::factorize(const SparseMat& A) {
  QUILT_ASSERT(A.isCompressed(), "SparseCholesky needs a compressed matrix");
  if (!impl_->analyzed || impl_->pattern != pattern_hash(A)) analyze(A);
  if (backend_ == SparseBackend::Cholmod) {
    impl_->cholmod.factorize(A);
    return impl_->cholmod.info() == Eigen::Success;
  }
  impl_->ldlt.refactorize(A);
  if (impl_->ldlt.info() != Eigen::Success) return false;
  // LDLᵀ succeeds on indefinite matrices; the callers need SPD (a descent direction).
  return impl_->ldlt.positive_diagonal();
}

VecX SparseCholesky::solve(const VecX& b) const {
  if (backend_ == SparseBackend::Cholmod) return impl_->cholmod.solve(b);
  return impl_->ldlt.solve(b);
}

void SparseCholesky::solve(const VecX& b, VecX& x) const {
  QUILT_ASSERT(&b != &x, "SparseCholesky::solve: b and x must differ");
  if (backend_ == SparseBackend::Cholmod) {
    x = impl_->cholmod.solve(b);
    return;
  }
  impl_->ldlt.solve_into(b, x);
}

long SparseCholesky::factor_nonzeros() const {
  // Both counts include the diagonal (Eigen keeps LDLᵀ's D apart from its unit-lower L).
  if (backend_ == SparseBackend::SimplicialLdlt) {
    return impl_->analyzed ? static_cast<long>(impl_->ldlt.matrixL().nestedExpression().nonZeros()) +
                                 static_cast<long>(impl_->ldlt.vectorD().size())
                           : 0;
  }
  auto& self = const_cast<Impl&>(*impl_);  // Eigen's cholmod() accessor is non-const
  // CHOLMOD records the factor's nonzero count in its common block after analysis.
  return impl_->analyzed ? static_cast<long>(self.cholmod.cholmod().lnz) : 0;
}

}  // namespace quilt
