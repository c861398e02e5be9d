#include "systems/reference/full_space_implicit.hpp"

#include <cmath>

#include "systems/step/sleep.hpp"

namespace quilt {

void init_full_space_workspace(const FemModel& fem, const Pins& pins, FullSpaceWorkspace& ws) {
  const SparseMat& P = fem.assembly->pattern;
  ws.K = P;
  ws.K_damping = P;
  ws.A = P;
  const int dofs = static_cast<int>(P.rows());
  ws.diagonal.assign(dofs, -1);
  ws.pinned_values.clear();
  auto pinned_dof = [&](int dof) { return !pins.is_pinned.empty() && pins.is_pinned[dof / 3]; };
  for (int c = 0; c < dofs; ++c)
    for (int k = P.outerIndexPtr()[c]; k < P.outerIndexPtr()[c + 1]; ++k) {
      const int r = P.innerIndexPtr()[k];
      if (r == c) ws.diagonal[c] = k;
      if (pinned_dof(r) || pinned_dof(c)) ws.pinned_values.push_back(k);
    }
  ws.force.setZero(dofs);
  ws.gradient.setZero(dofs);
  ws.dx.setZero(dofs);
  ws.x_trial.setZero(dofs);
  ws.x.setZero(dofs);
  ws.y.setZero(dofs);
  ws.scratch.setZero(dofs);
  ws.solver = SparseCholesky(ws.solver.backend());
  ws.solver.analyze(ws.A);
}

namespace {

bool all_finite(const VecX& v) { return v.allFinite(); }

// vᵀ K v without a temporary.
double sparse_quadratic(const SparseMat& K, const VecX& v) {
  double q = 0.0;
  for (int j = 0; j < K.outerSize(); ++j) {
    double column = 0.0;
    for (SparseMat::InnerIterator it(K, j); it; ++it) column += it.value() * v[it.index()];
    q += column * v[j];
  }
  return q;
}

double contact_potential(const std::vector<VertexContact>* contacts, const VecX& x, double h) {
  if (!contacts) return 0.0;
  double phi = 0.0;
  for (const VertexContact& c : *contacts) {
    const Vec3 dx = x.segment<3>(3 * c.vertex) - c.x0;
    const double p = c.depth - c.normal.dot(dx);
    phi += h * h * 0.5 * c.kn * p * p;
    phi += 0.5 * h * dx.dot(c.D * dx) - h * h * (c.D * c.rigid_velocity).dot(dx);
  }
  return phi;
}

// Φ(x) of the header, without the terms constant in x.
double incremental_potential(const FemModel& fem, const VecX& x, const VecX& y, const VecX& x0,
                             const VecX& f_ext, const SparseMat& K_damping, double h,
                             VecX& scratch, const std::vector<VertexContact>* contacts) {
  const int n = static_cast<int>(fem.vertex_mass.size());
  double inertia = 0.0, damping_mass = 0.0;
  for (int k = 0; k < n; ++k) {
    inertia += fem.vertex_mass[k] * (x.segment<3>(3 * k) - y.segment<3>(3 * k)).squaredNorm();
    damping_mass += fem.vertex_mass[k] * (x.segment<3>(3 * k) - x0.segment<3>(3 * k)).squaredNorm();
  }
  double phi = 0.5 * inertia + h * h * (compute_elastic_energy(*fem.assembly, x) - f_ext.dot(x));
  phi += 0.5 * h * fem.damping.alpha * damping_mass;
  if (fem.damping.beta != 0.0) {
    scratch.noalias() = x - x0;
    phi += 0.5 * h * fem.damping.beta * sparse_quadratic(K_damping, scratch);
  }
  return phi + contact_potential(contacts, x, h);
}


}  // namespace

void add_sparse_product(const SparseMat& K, const VecX& v, double s, VecX& out) {
  for (int j = 0; j < K.outerSize(); ++j) {
    const double vj = s * v[j];
    for (SparseMat::InnerIterator it(K, j); it; ++it) out[it.index()] += it.value() * vj;
  }
}

bool build_and_factorize(const FemModel& fem, const Pins& pins, double h, FullSpaceWorkspace& ws,
                         const std::vector<VertexContact>* contacts) {
  build_system_matrix(fem, pins, h, ws, contacts);
  return ws.solver.factorize(ws.A);
}

void build_system_matrix(const FemModel& fem, const Pins& pins, double h, FullSpaceWorkspace& ws,
                         const std::vector<VertexContact>* contacts) {
  const double alpha = fem.damping.alpha, beta = fem.damping.beta;
  const int n = static_cast<int>(fem.vertex_mass.size());
  double* a = ws.A.valuePtr();
  const double* k = ws.K.valuePtr();
  const double* kd = ws.K_damping.valuePtr();
  const int nnz = static_cast<int>(ws.A.nonZeros());
  if (beta != 0.0)
    for (int i = 0; i < nnz; ++i) a[i] = h * h * k[i] + h * beta * kd[i];
  else
    for (int i = 0; i < nnz; ++i) a[i] = h * h * k[i];
  for (int d = 0; d < 3 * n; ++d) a[ws.diagonal[d]] += (1.0 + h * alpha) * fem.vertex_mass[d / 3];
  if (contacts)
    for (const VertexContact& c : *contacts) {
      // The vertex's own 3 × 3 block is in the pattern (its elements couple its dofs).
      const Mat3 H = h * c.D + h * h * c.kn * c.normal * c.normal.transpose();
      for (int j = 0; j < 3; ++j) {
        const int col = 3 * c.vertex + j;
        for (int k = ws.A.outerIndexPtr()[col]; k < ws.A.outerIndexPtr()[col + 1]; ++k) {
          const int row = ws.A.innerIndexPtr()[k];
          if (row >= 3 * c.vertex && row < 3 * c.vertex + 3) a[k] += H(row - 3 * c.vertex, j);
        }
      }
    }
  for (int i : ws.pinned_values) a[i] = 0.0;
  for (int v : pins.vertices)
    for (int c = 0; c < 3; ++c) a[ws.diagonal[3 * v + c]] = 1.0;
}

StepStatus step_full_space(const FemModel& fem, const Pins& pins, const VecX& f_ext,
                           const WorldSettings& settings, double h, FullSpaceState& state,
                           FullSpaceWorkspace& ws, std::vector<VertexContact>* contacts) {
  if (contacts && contacts->empty()) contacts = nullptr;
  StepStatus status;
  const int n = static_cast<int>(fem.vertex_mass.size());
  // Per-step vectors live in the workspace: nothing is allocated here once it is sized.
  const VecX& x0 = state.x;
  VecX& y = ws.y;
  y.noalias() = state.x + h * state.v;
  const double alpha = fem.damping.alpha, beta = fem.damping.beta;

  // Initial guess: the current positions (so the first stiffness is K(x), reused for βK), or
  // with FullSpaceGuess::Predicted where the velocities alone lead, y (then K(y) serves βK,
  // as for a full-space domain, which linearises there).
  VecX& x = ws.x;
  x = settings.full_space_guess == FullSpaceGuess::Predicted ? y : x0;
  for (std::size_t p = 0; p < pins.vertices.size(); ++p)
    x.segment<3>(3 * pins.vertices[p]) = pins.targets.col(p);

  double g0 = -1.0;
  // Absolute floor: a residual this small is converged even if ‖g₀‖ was tiny (a body at rest).
  const double floor = 1e-13 * std::max(fem.total_mass, 1e-30);
  ws.newton_iterations = 0;
  ws.residual = 0.0;
  // The first iteration (whose stiffness also serves the Rayleigh term, which must be PSD to
  // dissipate) projects each element's stiffness to PSD; later iterations use the exact
  // stiffness while M + hD + h²K stays positive definite and fall back to the projection when
  // it does not. Projection everywhere costs quadratic convergence on bending bodies: the
  // clamped eigenvalues (≈ μ·strain per element) are large next to the soft global bending
  // modes, and Newton creeps at rate ≈ 0.5 (measured: 12 iterations per step on beam3_tet
  // at h = 0.01, against 3 with this scheme).
  bool project = true;
  const int max_iterations = settings.newton_iterations > 0 ? settings.newton_iterations : 20;
  for (int it = 0; it <= max_iterations; ++it) {
    const AssemblyStats st = compute_forces_and_stiffness(*fem.assembly, x, ws.force, ws.K, project);
    ws.clamped_elements = st.clamped_elements;
    ws.inverted_elements = st.inverted_elements;
    if (it == 0 && beta != 0.0)
      std::copy(ws.K.valuePtr(), ws.K.valuePtr() + ws.K.nonZeros(), ws.K_damping.valuePtr());

    // g = M(x−y) − h²(f + f_ext) + h(αM + βK₀)(x−x0)
    for (int k = 0; k < n; ++k) {
      const double m = fem.vertex_mass[k];
      ws.gradient.segment<3>(3 * k) = m * (x.segment<3>(3 * k) - y.segment<3>(3 * k)) +
                                      h * alpha * m * (x.segment<3>(3 * k) - x0.segment<3>(3 * k));
    }
    ws.gradient.noalias() -= h * h * (ws.force + f_ext);
    if (beta != 0.0) {
      ws.scratch.noalias() = x - x0;
      add_sparse_product(ws.K_damping, ws.scratch, h * beta, ws.gradient);
    }
    if (contacts)
      for (const VertexContact& c : *contacts) {
        const Vec3 dx = x.segment<3>(3 * c.vertex) - c.x0;
        const double p = c.depth - c.normal.dot(dx);
        const Vec3 g = h * (c.D * dx) - h * h * (c.D * c.rigid_velocity) - h * h * c.kn * p * c.normal;
        ws.gradient.segment<3>(3 * c.vertex) += g;
      }
    for (int v : pins.vertices) ws.gradient.segment<3>(3 * v).setZero();

    const double gnorm = ws.gradient.norm();
    if (!std::isfinite(gnorm)) {
      status.set(StepFlag::NonFiniteState);
      status.message = "full_space_implicit: non-finite residual";
      return status;
    }
    if (it == 0) g0 = gnorm;
    ws.residual = g0 > 0 ? gnorm / g0 : 0.0;
    if (gnorm <= settings.newton_tolerance * g0 || gnorm <= floor) break;
    if (it == max_iterations) {
      status.set(StepFlag::NewtonNotConverged);
      break;
    }

    bool factored = build_and_factorize(fem, pins, h, ws, contacts);
    if (!factored && !project) {
      // Indefinite: redo this iteration with the projected stiffness (same x, same g).
      project = true;
      compute_forces_and_stiffness(*fem.assembly, x, ws.force, ws.K, true);
      factored = build_and_factorize(fem, pins, h, ws, contacts);
    }
    if (!factored) {
      status.set(StepFlag::FactorizationFailed);
      status.message = "full_space_implicit: Newton matrix is not positive definite";
      return status;
    }
    ws.scratch = -ws.gradient;
    ws.solver.solve(ws.scratch, ws.dx);
    ++ws.newton_iterations;
    project = false;

    double s = 1.0;
    // Skip the search where Φ's round-off hides the predicted decrease (see static_solve).
    const double slope = ws.gradient.dot(ws.dx);
    const double phi0 = settings.line_search
                            ? incremental_potential(fem, x, y, x0, f_ext, ws.K_damping, h, ws.scratch, contacts)
                            : 0.0;
    if (settings.line_search && -slope > 1e-11 * (std::abs(phi0) + 1e-300)) {
      // Armijo backtracking on Φ; the PSD Hessian makes dx a descent direction.
      for (int ls = 0; ls < 12; ++ls) {
        ws.x_trial = x + s * ws.dx;
        const double phi = incremental_potential(fem, ws.x_trial, y, x0, f_ext, ws.K_damping, h, ws.scratch, contacts);
        if (std::isfinite(phi) && phi <= phi0 + 1e-4 * s * slope) break;
        s *= 0.5;
      }
    }
    x += s * ws.dx;
  }

  if (!all_finite(x)) {
    status.set(StepFlag::NonFiniteState);
    status.message = "full_space_implicit: non-finite positions";
    return status;
  }
  if (ws.clamped_elements > 0) status.set(StepFlag::ElementsClamped);
  if (contacts)
    for (VertexContact& c : *contacts) {
      const Vec3 dx = x.segment<3>(3 * c.vertex) - c.x0;
      const double p = c.depth - c.normal.dot(dx);
      c.force = c.D * (c.rigid_velocity - dx / h) + c.kn * p * c.normal;
    }
  state.v.noalias() = (x - x0) / h;
  state.x = x;
  return status;
}

StepStatus FullSpaceImplicit::run(Access<reads, writes> registry, const StepContext& ctx) {
  const WorldSettings& settings = registry.context<const WorldSettings>();
  StepStatus all;
  registry.view<const Body, const FemModel, const Pins, StepForces, FullSpaceState, FullSpaceWorkspace>(kAwakeOnly).each(
      [&](Entity, const Body& body, const FemModel& fem, const Pins& pins, StepForces& forces,
          FullSpaceState& state, FullSpaceWorkspace& ws) {
        if (body.method != BodyMethod::Full || all.failed()) return;
        StepStatus s = step_full_space(fem, pins, forces.external, settings, ctx.h, state, ws, &forces.contacts);
        if (!s.message.empty()) s.message = "body '" + body.name + "': " + s.message;
        all.merge(s);
      });
  return all;
}

}  // namespace quilt
