// The budget search's cheap reference (issue 18): how far a reduced run is from the
// full-space run of the same loads, without running full space.
//
// Full-space backward Euler (systems/reference/full_space_implicit.hpp) makes, with
// Δ_t = x_t − x_{t−1},
//   G_t(x) = M(Δ_t − Δ_{t−1}) − h²(f(x_t) + f_ext) + h D Δ_t = 0,   D = αM + βK.
// A reduced run's reconstructed positions x̃_t leave a defect g_t = G_t(x̃) in these equations.
// Linearising f about the reduced run (f(x) − f(x̃) ≈ −K(x̃) e), the error e_t = x_t − x̃_t obeys
//   (M + hD + h²K) ε_t = M ε_{t−1} − h²K e_{t−1} − g_t,   e_t = e_{t−1} + ε_t,
// from e = ε = 0 at the shared start: full-space backward Euler of the linearised body driven
// by the reduced run's defect. It is exact for a linear material; otherwise its own error is
// of the order of the change of K across e, a share of e that falls with e.
//
// Measured (tests/physics/budget_estimate_test.cpp, the paper's beam against full space): in
// the linear regime the estimated field is the measured one to 5e-6; at 2 g, for runs with
// three Newton iterations, to 3.4% (8 modes) and 3.2% (16 modes), for runs with one iteration
// to only 20–30%. So the budget search does not estimate each candidate: it corrects its finest
// three-iteration model once and measures every candidate against that (budget_search.hpp).
//
// Each step costs one stiffness assembly at x̃_t and one solve with its exact tangent, no
// Newton iterations. The tangent is refreshed every step, and it is the exact one
// (PSD-projected only where the exact one makes the system indefinite): a stiffness held 3 or
// 12 steps put the beam's estimates at 0.07–3× the measured error, the projected tangent at
// 0.50–0.86×, the exact one every step at 0.86–1.18× (errors below 1e-2, one-iteration runs).
// The solve is conjugate gradients preconditioned by the last factorization, to a relative
// residual of kCgTolerance (the error field of a factorization every step to 1.2e-5 on the beam
// at 2 g), started from the last step's ε. It refactorizes when that takes more than kMaxCgIterations or meets negative
// curvature, and where a step's iterations pass the mean cost per step since the last
// factorization (counted as kFactorizationIterations): the factorization was two thirds of a
// step (armadillo_101k: about 1.0 s a step with one every step, against 3.3–3.8 s for full
// space to its tolerance). On armadillo_101k's scene protocol (120 steps) the start and the
// balance took 1,194 CG iterations and 10 factorizations to 1e-8 where a cold start
// refactorizing at 25 iterations took 1,789 and 7; at 28–30 ms an iteration and 1.4–1.7 s a
// factorization. To 1e-5: 799 and 9, the solves 33 s of the correction's 45.
//
// Pinned dofs carry no error (their rows are identity, their defect zero).
#pragma once

#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_workspace.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/engine/math/types.hpp"

namespace quilt {

class LinearizedErrorEstimate {
 public:
  /// `fem` and `pins` must outlive the estimate. `x0` (3n) is the shared start, `v0` (3n, or
  /// empty: at rest) its velocity, which both runs start with (a rigid motion, which the
  /// reduced run holds exactly).
  LinearizedErrorEstimate(const FemModel& fem, const Pins& pins, double h, const VecX& x0, const VecX& v0 = VecX());

  /// The reduced run's positions after its next step and the external force (3n, N) the step
  /// had. False once a factorization failed or a value went non-finite (then `error()` is +inf).
  bool observe(const VecX& x, const VecX& f_ext);

  /// Σ_t ‖e_t‖² over the steps observed (all vertices, m²).
  double sum_squared_error() const { return sum2_; }
  /// The current estimated error e_t (3n).
  const VecX& error() const { return e_; }
  /// Factorizations and conjugate-gradient iterations so far.
  int factorizations() const { return factorizations_; }
  int cg_iterations() const { return cg_iterations_; }

  static constexpr int kMaxCgIterations = 25;
  /// CG stops at this relative residual ‖r‖/‖b‖. The linearisation itself is good to a few
  /// percent (above), so its solves need no more: at 1e-8 the correction of armadillo_101k's
  /// scene protocol took 58 s, at 1e-5 45 s, with the same choice and predicted error.
  static constexpr double kCgTolerance = 1e-5;
  /// A factorization's cost in CG iterations (each one solve with it and one product with A):
  /// 1.4–1.7 s against 28–30 ms on armadillo_101k (60K dofs).
  static constexpr int kFactorizationIterations = 50;
  /// Factorize every step instead (what the CG path is checked against).
  void factor_every_step(bool on) { every_step_ = on; }

 private:
  /// Factorizes ws_.A (the exact tangent's), else the projected tangent's (ws_.K, ws_.force
  /// and rhs_ redone for it); false when neither factorizes.
  bool factorize(const VecX& x, const VecX& f_ext);
  /// rhs_ = M ε_prev − h²K e_prev − g from ws_.force and ws_.K (at x).
  void make_rhs(const VecX& x, const VecX& f_ext);
  /// eps_ = A⁻¹ rhs_ by preconditioned CG with the last factorization, started from eps_ (the
  /// last step's); false (eps_ unchanged) when it needs more than kMaxCgIterations or A shows
  /// negative curvature.
  bool solve_cg();

  const FemModel& fem_;
  const Pins& pins_;
  double h_;
  FullSpaceWorkspace ws_;  ///< K, K_damping, A and its factorization, as full space keeps them
  VecX x_prev_, delta_prev_, e_, eps_, rhs_;
  VecX cg_r_, cg_z_, cg_p_, cg_q_, cg_x_;  ///< CG's residual, preconditioned residual, direction, A p, iterate
  double sum2_ = 0.0;
  bool failed_ = false;
  bool factored_ = false, every_step_ = false;
  int factorizations_ = 0, cg_iterations_ = 0;
  int cycle_steps_ = 0, cycle_iterations_ = 0;  ///< CG steps and their iterations on the current factorization
  bool refactor_next_ = false;
};

}  // namespace quilt
