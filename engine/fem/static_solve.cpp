#include "quilt/engine/fem/static_solve.hpp"

#include <cmath>
#include <string>

namespace quilt {

Result<StaticResult> solve_static(const FemAssembly& fem, const Pins& pins, const VecX& f_ext,
                                  const StaticSettings& settings) {
  const int dofs = 3 * fem.vertex_count;
  auto pinned_dof = [&](int d) { return !pins.is_pinned.empty() && pins.is_pinned[d / 3]; };
  if (pins.empty())
    return Error{"", 0, "pins", "static: a body without pins has no static equilibrium under load"};

  VecX x = fem.rest_x;
  for (std::size_t p = 0; p < pins.vertices.size(); ++p)
    x.segment<3>(3 * pins.vertices[p]) = pins.targets.col(p);

  SparseMat K = fem.pattern, A = fem.pattern;
  std::vector<int> diag(dofs, -1), pinned_values;
  for (int c = 0; c < dofs; ++c)
    for (int k = A.outerIndexPtr()[c]; k < A.outerIndexPtr()[c + 1]; ++k) {
      const int r = A.innerIndexPtr()[k];
      if (r == c) diag[c] = k;
      if (pinned_dof(r) || pinned_dof(c)) pinned_values.push_back(k);
    }
  SparseCholesky solver(settings.backend);
  solver.analyze(A);

  VecX force(dofs), g(dofs), dx(dofs), trial(dofs);
  auto zero_pinned = [&](VecX& v) {
    for (int p : pins.vertices) v.segment<3>(3 * p).setZero();
  };
  VecX f_free = f_ext;
  zero_pinned(f_free);
  const double scale = std::max(f_free.norm(), 1e-300);

  StaticResult out;
  for (int s = 1; s <= settings.load_steps; ++s) {
    const VecX f = f_ext * (static_cast<double>(s) / settings.load_steps);
    auto potential = [&](const VecX& y) { return compute_elastic_energy(fem, y) - f.dot(y); };
    bool converged = false;
    double previous = 1e300;
    for (int it = 0; it < settings.max_iterations; ++it) {
      compute_forces_and_stiffness(fem, x, force, K, /*project_psd=*/true);
      g = -(force + f);
      zero_pinned(g);
      out.residual = g.norm() / scale;
      if (!std::isfinite(out.residual))
        return Error{"", 0, "", "static: non-finite residual at load step " + std::to_string(s)};
      // Round-off floor: on large, bending-dominated meshes the residual stalls near 1e-8
      // (measured on a 36K-dof cantilever); a stall within 100× of the tolerance is converged.
      const bool stalled = out.residual < 100.0 * settings.tolerance && out.residual > 0.7 * previous;
      previous = out.residual;
      if (out.residual <= settings.tolerance || stalled) {
        converged = true;
        break;
      }
      std::copy(K.valuePtr(), K.valuePtr() + K.nonZeros(), A.valuePtr());
      for (int i : pinned_values) A.valuePtr()[i] = 0.0;
      for (int p : pins.vertices)
        for (int c = 0; c < 3; ++c) A.valuePtr()[diag[3 * p + c]] = 1.0;
      if (!solver.factorize(A))
        return Error{"", 0, "", "static: stiffness is singular (is the body pinned enough?)"};
      dx = solver.solve(-g);
      ++out.iterations;
      const double pi0 = potential(x), slope = g.dot(dx);
      double step = 1.0;
      // Near convergence the predicted decrease falls below the round-off of Π itself and
      // Armijo can no longer tell better from worse: take the Newton step as it is.
      const bool resolvable = -slope > 1e-11 * (std::abs(pi0) + 1e-300);
      for (int ls = 0; resolvable && ls < 20; ++ls) {
        trial = x + step * dx;
        const double pi = potential(trial);
        if (std::isfinite(pi) && pi <= pi0 + 1e-4 * step * slope) break;
        step *= 0.5;
      }
      x += step * dx;
    }
    if (!converged)
      return Error{"", 0, "", "static: Newton did not converge at load step " + std::to_string(s) +
                                  " (relative residual " + std::to_string(out.residual) +
                                  "); try more load steps"};
  }
  out.x = std::move(x);
  return out;
}

}  // namespace quilt
