#include "systems/world/budget_estimate.hpp"

#include <cmath>

namespace quilt {

namespace {

// out += s K v, column by column (K is stored full, both triangles).
void add_product(const SparseMat& K, const VecX& v, double s, VecX& out) {
  for (int j = 0; j < K.outerSize(); ++j) {
    const double vj = s * v[j];
    for (SparseMat::InnerIterator it(K, j); it; ++it) out[it.index()] += it.value() * vj;
  }
}

}  // namespace

LinearizedErrorEstimate::LinearizedErrorEstimate(const FemModel& fem, const Pins& pins, double h, const VecX& x0)
    : fem_(fem), pins_(pins), h_(h) {
  const SparseMat& P = fem.assembly->pattern;
  K_ = P;
  A_ = P;
  if (fem.damping.beta != 0.0) K_damping_ = P;
  const int dofs = static_cast<int>(P.rows());
  diagonal_.assign(dofs, -1);
  auto pinned_dof = [&](int dof) { return !pins.is_pinned.empty() && pins.is_pinned[dof / 3]; };
  for (int c = 0; c < dofs; ++c)
    for (int k = P.outerIndexPtr()[c]; k < P.outerIndexPtr()[c + 1]; ++k) {
      const int r = P.innerIndexPtr()[k];
      if (r == c) diagonal_[c] = k;
      if (pinned_dof(r) || pinned_dof(c)) pinned_values_.push_back(k);
    }
  solver_.analyze(A_);
  x_prev_ = x0;
  delta_prev_.setZero(dofs);
  e_.setZero(dofs);
  eps_.setZero(dofs);
  force_.setZero(dofs);
  rhs_.setZero(dofs);
  scratch_.setZero(dofs);
  rhs_scratch_.setZero(dofs);
}

bool LinearizedErrorEstimate::refactor(const VecX& x) {
  // Where the exact tangent makes M + hD + h²K indefinite (elements near inversion), the
  // projected one: an estimate a little low there beats none.
  return refactor(x, false) || refactor(x, true);
}

bool LinearizedErrorEstimate::refactor(const VecX& x, bool project) {
  // The PSD-projected stiffness, as full space's first Newton iteration (and its Rayleigh
  // term) uses: the linearised body must dissipate, not grow, where an element is compressed.
  // The exact tangent, not the PSD projection full space's first Newton iteration uses: with
  // the projection (stiffer where elements compress) the estimate was 0.50–0.86 of the
  // measured error on the paper's beam, with the exact one 0.86–1.18 (errors below 1e-2).
  compute_forces_and_stiffness(*fem_.assembly, x, force_, K_, project);
  const double alpha = fem_.damping.alpha, beta = fem_.damping.beta, h = h_;
  double* a = A_.valuePtr();
  const double* k = K_.valuePtr();
  for (Eigen::Index i = 0; i < A_.nonZeros(); ++i) a[i] = (h * h + h * beta) * k[i];
  const int n = static_cast<int>(fem_.vertex_mass.size());
  for (int d = 0; d < 3 * n; ++d) a[diagonal_[d]] += (1.0 + h * alpha) * fem_.vertex_mass[d / 3];
  for (int i : pinned_values_) a[i] = 0.0;
  for (int v : pins_.vertices)
    for (int c = 0; c < 3; ++c) a[diagonal_[3 * v + c]] = 1.0;
  return solver_.factorize_analysed(A_);
}

bool LinearizedErrorEstimate::observe(const VecX& x, const VecX& f_ext) {
  if (failed_) return false;
  if (!x.allFinite() || x.size() != x_prev_.size()) return failed_ = true, sum2_ = INFINITY, false;
  // The tangent at x̃_t, where f(x_t) − f(x̃_t) ≈ −K e_t is linearised (its assembly gives
  // f(x̃_t) too).
  if (!refactor(x)) return failed_ = true, sum2_ = INFINITY, false;
  const double alpha = fem_.damping.alpha, beta = fem_.damping.beta, h = h_;
  const int n = static_cast<int>(fem_.vertex_mass.size());
  // The defect g = M(Δ − Δ_prev) − h²(f + f_ext) + h(αM + βK)Δ, and the right-hand side
  // M ε_prev − h²K e_prev − g.
  scratch_.noalias() = x - x_prev_;  // Δ
  for (int k = 0; k < 3 * n; ++k) {
    const double m = fem_.vertex_mass[k / 3];
    const double g = m * (scratch_[k] - delta_prev_[k]) - h * h * (force_[k] + f_ext[k]) + h * alpha * m * scratch_[k];
    rhs_[k] = m * eps_[k] - g;
  }
  if (beta != 0.0) {
    // Full space freezes βK at the step start's state: the defect does too (one stiffness
    // assembly a step more, only with stiffness damping).
    compute_forces_and_stiffness(*fem_.assembly, x_prev_, rhs_scratch_, K_damping_, /*project_psd=*/true);
    add_product(K_damping_, scratch_, -h * beta, rhs_);
  }
  add_product(K_, e_, -h * h, rhs_);
  for (int v : pins_.vertices) rhs_.segment<3>(3 * v).setZero();
  solver_.solve_reusing(rhs_, eps_);
  e_ += eps_;
  delta_prev_ = scratch_;
  x_prev_ = x;
  ++steps_;
  const double e2 = e_.squaredNorm();
  if (!std::isfinite(e2)) return failed_ = true, sum2_ = INFINITY, false;
  sum2_ += e2;
  return true;
}

}  // namespace quilt
