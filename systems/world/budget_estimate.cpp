#include "systems/world/budget_estimate.hpp"

#include <cmath>

#include "systems/reference/full_space_implicit.hpp"

namespace quilt {

LinearizedErrorEstimate::LinearizedErrorEstimate(const FemModel& fem, const Pins& pins, double h, const VecX& x0,
                                                 const VecX& v0)
    : fem_(fem), pins_(pins), h_(h) {
  // Full space's own matrices and factorization (systems/reference/full_space_implicit.hpp).
  init_full_space_workspace(fem, pins, ws_);
  x_prev_ = x0;
  const Eigen::Index dofs = x0.size();
  // Backward Euler's previous step is h v: Δ_{t−1} = h v_{t−1} (pinned vertices do not move).
  delta_prev_.setZero(dofs);
  if (v0.size() == dofs) delta_prev_ = h * v0;
  for (int v : pins.vertices) delta_prev_.segment<3>(3 * v).setZero();
  e_.setZero(dofs);
  eps_.setZero(dofs);
  rhs_.setZero(dofs);
}

bool LinearizedErrorEstimate::factorize(const VecX& x, const VecX& f_ext) {
  ++factorizations_;
  if ((factored_ = ws_.solver.factorize(ws_.A))) return true;
  // Where the exact tangent makes M + hD + h²K indefinite (elements near inversion), the
  // projected one: an estimate a little low there beats none. Its K enters the right side too.
  compute_forces_and_stiffness(*fem_.assembly, x, ws_.force, ws_.K, /*project_psd=*/true);
  make_rhs(x, f_ext);
  return factored_ = build_and_factorize(fem_, pins_, h_, ws_);
}

void LinearizedErrorEstimate::make_rhs(const VecX& x, const VecX& f_ext) {
  const double alpha = fem_.damping.alpha, beta = fem_.damping.beta, h = h_;
  const int n = static_cast<int>(fem_.vertex_mass.size());
  // The defect g = M(Δ − Δ_prev) − h²(f + f_ext) + h(αM + βK)Δ, and the right-hand side
  // M ε_prev − h²K e_prev − g.
  VecX& delta = ws_.dx;
  delta.noalias() = x - x_prev_;
  for (int k = 0; k < 3 * n; ++k) {
    const double m = fem_.vertex_mass[k / 3];
    const double g = m * (delta[k] - delta_prev_[k]) - h * h * (ws_.force[k] + f_ext[k]) + h * alpha * m * delta[k];
    rhs_[k] = m * eps_[k] - g;
  }
  if (beta != 0.0) add_sparse_product(ws_.K_damping, delta, -h * beta, rhs_);
  add_sparse_product(ws_.K, e_, -h * h, rhs_);
  for (int v : pins_.vertices) rhs_.segment<3>(3 * v).setZero();
}

// Written out rather than Eigen's ConjugateGradient (which takes a custom preconditioner): the
// fallback to the projected tangent needs to know when A shows negative curvature, which
// Eigen's solver neither reports nor stops on.
bool LinearizedErrorEstimate::solve_cg() {
  const Eigen::Index dofs = rhs_.size();
  if (cg_r_.size() != dofs) cg_r_.resize(dofs), cg_z_.resize(dofs), cg_p_.resize(dofs), cg_q_.resize(dofs), cg_x_.resize(dofs);
  const double b2 = rhs_.squaredNorm();
  VecX& x = cg_x_;
  if (b2 == 0.0) return eps_.setZero(), true;
  // From the last step's ε: the error's increment changes little from step to step.
  x = eps_;
  cg_r_ = rhs_;
  add_sparse_product(ws_.A, x, -1.0, cg_r_);
  if (cg_r_.squaredNorm() <= kCgTolerance * kCgTolerance * b2) return eps_ = x, true;
  ws_.solver.solve_reusing(cg_r_, cg_z_);
  cg_p_ = cg_z_;
  double rz = cg_r_.dot(cg_z_);
  for (int it = 1; it <= kMaxCgIterations; ++it) {
    cg_q_.setZero();
    add_sparse_product(ws_.A, cg_p_, 1.0, cg_q_);
    const double pq = cg_p_.dot(cg_q_);
    if (!(pq > 0.0)) return false;  // negative curvature (or NaN): refactorize
    const double a = rz / pq;
    x.noalias() += a * cg_p_;
    cg_r_.noalias() -= a * cg_q_;
    ++cg_iterations_;
    if (cg_r_.squaredNorm() <= kCgTolerance * kCgTolerance * b2) return eps_ = x, true;
    ws_.solver.solve_reusing(cg_r_, cg_z_);
    const double rz_next = cg_r_.dot(cg_z_);
    cg_p_ = cg_z_ + (rz_next / rz) * cg_p_;
    rz = rz_next;
  }
  return false;
}

bool LinearizedErrorEstimate::observe(const VecX& x, const VecX& f_ext) {
  if (failed_) return false;
  if (!x.allFinite() || x.size() != x_prev_.size()) return failed_ = true, sum2_ = INFINITY, false;
  const double beta = fem_.damping.beta;
  // Full space freezes βK at the step start's state: the defect and the matrix do too (one
  // stiffness assembly a step more, only with stiffness damping).
  if (beta != 0.0) compute_forces_and_stiffness(*fem_.assembly, x_prev_, ws_.scratch, ws_.K_damping, /*project_psd=*/true);
  // The exact tangent at x̃_t, where f(x_t) − f(x̃_t) ≈ −K e_t is linearised (its assembly
  // gives f(x̃_t) too), not the PSD projection full space's first Newton iteration uses: with
  // the projection (stiffer where elements compress) the estimate was 0.50–0.86 of the
  // measured error on the paper's beam, with the exact one 0.86–1.18 (errors below 1e-2).
  // Solved by CG on the last factorization while that converges, else factorized.
  compute_forces_and_stiffness(*fem_.assembly, x, ws_.force, ws_.K, /*project_psd=*/false);
  build_system_matrix(fem_, pins_, h_, ws_);
  make_rhs(x, f_ext);
  const int before = cg_iterations_;
  if (!(factored_ && !every_step_ && !refactor_next_ && solve_cg())) {
    if (!factorize(x, f_ext)) return failed_ = true, sum2_ = INFINITY, false;
    ws_.solver.solve_reusing(rhs_, eps_);
    cycle_steps_ = cycle_iterations_ = 0;
    refactor_next_ = false;
  } else {
    // A cycle of k steps on one factorization costs F + Σ its (F in CG iterations); per step it
    // is least about where a step's iterations reach that mean, so refactorize there.
    const int its = cg_iterations_ - before;
    ++cycle_steps_;
    cycle_iterations_ += its;
    refactor_next_ = its * cycle_steps_ > kFactorizationIterations + cycle_iterations_;
  }
  e_ += eps_;
  delta_prev_ = ws_.dx;
  x_prev_ = x;
  const double e2 = e_.squaredNorm();
  if (!std::isfinite(e2)) return failed_ = true, sum2_ = INFINITY, false;
  sum2_ += e2;
  return true;
}

}  // namespace quilt
