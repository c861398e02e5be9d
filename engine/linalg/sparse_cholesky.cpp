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

struct SparseCholesky::Impl {
  Eigen::CholmodSupernodalLLT<SparseMat, Eigen::Lower> cholmod;
  Eigen::SimplicialLDLT<SparseMat, Eigen::Lower> ldlt;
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
    impl_->ldlt.analyzePattern(A);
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
  impl_->ldlt.factorize(A);
  if (impl_->ldlt.info() != Eigen::Success) return false;
  // LDLᵀ succeeds on indefinite matrices; the callers need SPD (a descent direction).
  return (impl_->ldlt.vectorD().array() > 0.0).all();
}

VecX SparseCholesky::solve(const VecX& b) const {
  if (backend_ == SparseBackend::Cholmod) return impl_->cholmod.solve(b);
  return impl_->ldlt.solve(b);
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
