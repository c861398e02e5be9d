#include "quilt/engine/linalg/sparse_cholesky.hpp"

#ifdef _OPENMP
#include <omp.h>
#endif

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
  // Z = D^(-1/2) L⁻¹ P B, so that Bᵀ A⁻¹ B = Zᵀ Z (D > 0: positive_diagonal()).
  void solve_lower(const MatX& B, MatX& Z) const {
    Z.resize(B.rows(), B.cols());
    Z.noalias() = permutationP() * B;
    matrixL().solveInPlace(Z);
    inv_sqrt_d_.resize(m_diag.size());  // a kept vector: the expression alone is a temporary
    inv_sqrt_d_ = m_diag.array().sqrt().inverse();
    Z.array().colwise() *= inv_sqrt_d_.array();
  }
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
  mutable VecX work_, inv_sqrt_d_;
  SparseMat permuted_;    // P A Pᵀ, upper triangle
  std::vector<int> map_;  // A's value index → permuted_'s (−1: upper-triangle entry of A, unread)
};

}  // namespace

// Eigen's wrapper with its factor in reach, for the half solves Eigen does not offer.
class ExposedCholmod : public Eigen::CholmodSupernodalLLT<SparseMat, Eigen::Lower> {
 public:
  cholmod_factor* factor() { return m_cholmodFactor; }
};

struct SparseCholesky::Impl {
  ExposedCholmod cholmod;
  ReusingLdlt ldlt;
  bool analyzed = false;
  std::uint64_t pattern = 0;  // hash of the analysed sparsity pattern
  // cholmod_solve2's result and workspace, kept so repeated solves allocate nothing.
  cholmod_dense *x = nullptr, *px = nullptr, *y = nullptr, *e = nullptr;
  ~Impl() {
    for (cholmod_dense** d : {&x, &px, &y, &e})
      if (*d) cholmod_free_dense(d, &cholmod.cholmod());
  }
  // X = op(B) through cholmod_solve2 into the kept handle `out`.
  void apply(int sys, const double* B, Eigen::Index rows, Eigen::Index cols, cholmod_dense** out) {
    cholmod_dense b{};
    b.nrow = static_cast<std::size_t>(rows);
    b.ncol = static_cast<std::size_t>(cols);
    b.nzmax = b.nrow * b.ncol;
    b.d = b.nrow;
    b.x = const_cast<double*>(B);
    b.xtype = CHOLMOD_REAL;
    b.dtype = CHOLMOD_DOUBLE;
    [[maybe_unused]] const int ok = cholmod_solve2(sys, cholmod.factor(), &b, nullptr, out, nullptr, &y, &e, &cholmod.cholmod());
    QUILT_ASSERT(ok, "SparseCholesky: cholmod_solve2 failed");
  }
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
  return numeric(A);
}

bool SparseCholesky::factorize_analysed(const SparseMat& A) {
  QUILT_ASSERT(impl_->analyzed && A.isCompressed(), "SparseCholesky::factorize_analysed before analyze");
  return numeric(A);
}

bool SparseCholesky::numeric(const SparseMat& A) {
  if (backend_ == SparseBackend::Cholmod) {
    // CHOLMOD's supernodal factorization opens OpenMP regions of CHOLMOD_OMP_NUM_THREADS (4,
    // fixed when Debian built it) threads. Between our regions of omp_get_max_threads() (2 here)
    // libgomp then starts two threads for each of its regions and ends them after: measured on
    // the octopus with its arm layer, 46 threads started per step and 10.3 ms of factorization
    // (6.0 ms with OMP_NUM_THREADS=1). Called from inside a region of our own, its regions are
    // nested and run on the calling thread (nesting is off by default), and no thread starts:
    // 4.5 ms. The full-space reference gains as much (`quilt bench full`, CHOLMOD, ms/step):
    // bunny_ipc_19k 391 → 195, alien_ipc_49k 1,160 → 569.
#ifdef _OPENMP
    if (omp_in_parallel() || omp_get_max_threads() == 1) {
      impl_->cholmod.factorize(A);
    } else {
#pragma omp parallel num_threads(2)
      {
#pragma omp master
        impl_->cholmod.factorize(A);
      }
    }
#else
    impl_->cholmod.factorize(A);  // (the file readers' fuzz build has no OpenMP)
#endif
    return impl_->cholmod.info() == Eigen::Success;
  }
  impl_->ldlt.refactorize(A);
  if (impl_->ldlt.info() != Eigen::Success) return false;
  // LDLᵀ succeeds on indefinite matrices; the callers need SPD (a descent direction).
  return impl_->ldlt.positive_diagonal();
}

void SparseCholesky::solve_lower(const MatX& B, MatX& Z) {
  if (backend_ != SparseBackend::Cholmod) {
    impl_->ldlt.solve_lower(B, Z);
    return;
  }
  impl_->apply(CHOLMOD_P, B.data(), B.rows(), B.cols(), &impl_->px);
  impl_->apply(CHOLMOD_L, static_cast<const double*>(impl_->px->x), B.rows(), B.cols(), &impl_->x);
  Z.resize(B.rows(), B.cols());
  std::copy_n(static_cast<const double*>(impl_->x->x), B.size(), Z.data());
}

void SparseCholesky::solve_reusing(const VecX& b, VecX& x) {
  if (backend_ != SparseBackend::Cholmod) {
    impl_->ldlt.solve_into(b, x);
    return;
  }
  impl_->apply(CHOLMOD_A, b.data(), b.size(), 1, &impl_->x);
  x.resize(b.size());
  std::copy_n(static_cast<const double*>(impl_->x->x), b.size(), x.data());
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
