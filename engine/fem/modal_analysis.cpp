#include "quilt/engine/fem/modal_analysis.hpp"

#include <Spectra/SymEigsShiftSolver.h>

#include "quilt/engine/linalg/sparse_cholesky.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

namespace quilt {

std::vector<double> ModalResult::frequencies_hz() const {
  std::vector<double> f(eigenvalues.size());
  for (Eigen::Index i = 0; i < eigenvalues.size(); ++i)
    f[i] = std::sqrt(std::max(eigenvalues[i], 0.0)) / (2.0 * std::numbers::pi);
  return f;
}

namespace {

// Spectra operator for (S − σI)⁻¹ with S = M^{-1/2} K M^{-1/2} (symmetric, standard form).
class ShiftInvertOp {
 public:
  using Scalar = double;
  explicit ShiftInvertOp(const SparseMat& S) : S_(S) {}
  Eigen::Index rows() const { return S_.rows(); }
  Eigen::Index cols() const { return S_.cols(); }
  void set_shift(double sigma) {
    SparseMat I(S_.rows(), S_.cols());
    I.setIdentity();
    ok_ = solver_.factorize(S_ - sigma * I);
  }
  void perform_op(const double* x_in, double* y_out) const {
    Eigen::Map<const VecX> x(x_in, S_.rows());
    Eigen::Map<VecX> y(y_out, S_.rows());
    y = solver_.solve(x);
  }
  bool ok() const { return ok_; }

 private:
  const SparseMat& S_;
  SparseCholesky solver_{SparseBackend::Auto};  // S − σI is SPD for σ < 0
  bool ok_ = false;
};

}  // namespace

Result<ModalResult> compute_modes(const FemAssembly& fem, const VecX& vertex_mass,
                                  const std::vector<char>& pinned, int count, Warnings& warnings) {
  const int n = fem.vertex_count;
  const bool free_body = pinned.empty() ||
                         std::none_of(pinned.begin(), pinned.end(), [](char c) { return c != 0; });
  // Free dofs only: pinned vertices are removed from the problem.
  std::vector<int> dof_of(3 * n, -1);
  std::vector<int> dofs;
  for (int k = 0; k < n; ++k)
    if (free_body || !pinned[k])
      for (int c = 0; c < 3; ++c) {
        dof_of[3 * k + c] = static_cast<int>(dofs.size());
        dofs.push_back(3 * k + c);
      }
  const int m = static_cast<int>(dofs.size());
  const int rigid = free_body ? 6 : 0;
  const int nev = count + rigid;
  if (count < 1) return Error{"", 0, "count", "modal: at least one mode must be requested"};
  if (nev >= m) return Error{"", 0, "count", "modal: more modes requested than free dofs"};

  VecX force;
  SparseMat K = fem.pattern;
  compute_forces_and_stiffness(fem, fem.rest_x, force, K, /*project_psd=*/false);

  // S = M^{-1/2} K M^{-1/2} restricted to free dofs: a standard symmetric problem with the
  // same eigenvalues, whose eigenvectors y give M-orthonormal φ = M^{-1/2} y.
  VecX inv_sqrt_m(m);
  for (int i = 0; i < m; ++i) {
    const double mass = vertex_mass[dofs[i] / 3];
    if (!(mass > 0.0)) return Error{"", 0, "", "modal: a free vertex has zero mass (unreferenced?)"};
    inv_sqrt_m[i] = 1.0 / std::sqrt(mass);
  }
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(K.nonZeros());
  for (int c = 0; c < K.outerSize(); ++c) {
    if (dof_of[c] < 0) continue;
    for (SparseMat::InnerIterator it(K, c); it; ++it) {
      const int r = dof_of[it.row()];
      if (r < 0) continue;
      trip.emplace_back(r, dof_of[c], it.value() * inv_sqrt_m[r] * inv_sqrt_m[dof_of[c]]);
    }
  }
  SparseMat S(m, m);
  S.setFromTriplets(trip.begin(), trip.end());

  // A shift just below zero keeps S − σI positive definite (free bodies have λ = 0) while the
  // wanted eigenvalues stay the ones of largest magnitude of (S − σI)⁻¹.
  const double mean_diag = S.diagonal().mean();
  const double sigma = -1e-8 * mean_diag;
  ShiftInvertOp op(S);
  const int ncv = std::min(m, std::max(2 * nev + 1, nev + 20));
  Spectra::SymEigsShiftSolver<ShiftInvertOp> eigs(op, nev, ncv, sigma);
  if (!op.ok()) return Error{"", 0, "", "modal: shifted stiffness could not be factored"};
  eigs.init();
  eigs.compute(Spectra::SortRule::LargestMagn, 1000, 1e-10, Spectra::SortRule::SmallestAlge);
  if (eigs.info() != Spectra::CompInfo::Successful)
    return Error{"", 0, "", "modal: eigensolver did not converge"};
  const VecX lambda = eigs.eigenvalues();   // ascending (SmallestAlge sort)
  const MatX Y = eigs.eigenvectors();

  ModalResult out;
  out.eigenvalues = lambda.tail(count);
  out.rigid_eigenvalues = lambda.head(rigid);
  out.modes = MatX::Zero(3 * n, count);
  for (int j = 0; j < count; ++j)
    for (int i = 0; i < m; ++i) out.modes(dofs[i], j) = Y(i, rigid + j) * inv_sqrt_m[i];
  if (rigid > 0) {
    const double worst = out.rigid_eigenvalues.cwiseAbs().maxCoeff();
    if (worst > 1e-6 * std::abs(out.eigenvalues[0]))
      warnings.push_back("modal: the six rigid eigenvalues of the free body are not near zero (largest |λ| = " +
                         std::to_string(worst) + " vs first elastic λ = " +
                         std::to_string(out.eigenvalues[0]) + "): the mesh may be disconnected");
  }
  return out;
}

}  // namespace quilt
