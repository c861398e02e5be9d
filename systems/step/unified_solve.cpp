#include "systems/step/unified_solve.hpp"

#include <chrono>
#include <set>

#include <Eigen/Cholesky>

#include "components/body.hpp"
#include "engine/util/profile.hpp"
#include "quilt/world_settings.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/unified_assembly.hpp"

namespace quilt {

void analyze_unified_system(const SubspaceModel& model, UnifiedSystem& sys) {
  BlockPattern p;
  p.sizes = model.size;
  for (const CouplingGroup& g : model.groups)
    for (std::size_t a = 0; a < g.owners.size(); ++a)
      for (std::size_t b = a + 1; b < g.owners.size(); ++b) p.off_diagonal.emplace_back(g.owners[a], g.owners[b]);
  sys.block.analyze(p, BlockOrdering::MinimumDegree);

  // The same block pattern as a sparse matrix, for CHOLMOD (values are copied per step).
  std::set<std::pair<int, int>> blocks;
  for (int i = 0; i < static_cast<int>(model.size.size()); ++i) blocks.insert({i, i});
  for (const auto& [a, b] : p.off_diagonal) blocks.insert({a, b}), blocks.insert({b, a});
  std::vector<Eigen::Triplet<double>> trip;
  for (const auto& [a, b] : blocks)
    for (int j = 0; j < model.size[b]; ++j)
      for (int i = 0; i < model.size[a]; ++i) trip.emplace_back(model.offset[a] + i, model.offset[b] + j, 1.0);
  sys.A_sparse.resize(model.dimension, model.dimension);
  sys.A_sparse.setFromTriplets(trip.begin(), trip.end());
  sys.A_sparse.makeCompressed();
  if (model.solver == ReducedSolver::Cholmod) sys.sparse.analyze(sys.A_sparse);
}

bool factorize_unified(const SubspaceModel& model, UnifiedSystem& sys) {
  switch (model.solver) {
    case ReducedSolver::Block:
      return sys.block.factorize(sys.A);
    case ReducedSolver::Cholmod: {
      SparseMat& S = sys.A_sparse;
      for (int c = 0; c < S.outerSize(); ++c)
        for (SparseMat::InnerIterator it(S, c); it; ++it) it.valueRef() = sys.A(it.row(), c);
      return sys.sparse.factorize(S);
    }
    case ReducedSolver::Lu:
      sys.lu.compute(sys.A);
      return std::isfinite(sys.lu.rcond()) && sys.lu.rcond() > 1e-300;
  }
  return false;
}

void solve_factorized(const SubspaceModel& model, UnifiedSystem& sys, const VecX& rhs, VecX& x) {
  switch (model.solver) {
    case ReducedSolver::Block:
      x = rhs;
      sys.block.solve(x);
      return;
    case ReducedSolver::Cholmod:
      x = sys.sparse.solve(rhs);
      return;
    case ReducedSolver::Lu:
      x = sys.lu.solve(rhs);
      return;
  }
}

namespace {

// Rigid rows first (deformation held: q̇' = 0 in this solve), then the deformation rows with
// the rigid velocities fixed: one block Gauss–Seidel sweep on A Q' = b, two solves per step.
bool solve_two_step(const SubspaceModel& model, UnifiedSystem& sys) {
  std::vector<int> rigid, deform;
  for (std::size_t i = 0; i < model.size.size(); ++i) {
    for (int k = 0; k < model.modes[i]; ++k) deform.push_back(model.offset[i] + k);
    for (int k = model.modes[i]; k < model.size[i]; ++k) rigid.push_back(model.offset[i] + k);
  }
  auto sub = [&](const std::vector<int>& rows, const std::vector<int>& cols) {
    MatX M(rows.size(), cols.size());
    for (std::size_t j = 0; j < cols.size(); ++j)
      for (std::size_t i = 0; i < rows.size(); ++i) M(i, j) = sys.A(rows[i], cols[j]);
    return M;
  };
  VecX V = VecX::Zero(rigid.size());
  if (!rigid.empty()) {
    VecX br(rigid.size());
    for (std::size_t i = 0; i < rigid.size(); ++i) br[i] = sys.b[rigid[i]];
    Eigen::LLT<MatX> llt(sub(rigid, rigid));
    if (llt.info() != Eigen::Success) return false;
    V = llt.solve(br);
  }
  VecX bq(deform.size());
  for (std::size_t i = 0; i < deform.size(); ++i) bq[i] = sys.b[deform[i]];
  if (!rigid.empty()) bq -= sub(deform, rigid) * V;
  Eigen::LLT<MatX> llt(sub(deform, deform));
  if (llt.info() != Eigen::Success) return false;
  const VecX qd = llt.solve(bq);
  for (std::size_t i = 0; i < rigid.size(); ++i) sys.solution[rigid[i]] = V[i];
  for (std::size_t i = 0; i < deform.size(); ++i) sys.solution[deform[i]] = qd[i];
  return true;
}

}  // namespace

bool solve_step(const SubspaceModel& model, UnifiedSystem& sys, std::string& message) {
  if (model.scheme == CouplingScheme::TwoStep) {
    if (solve_two_step(model, sys)) return true;
    message = "the two-step system is not positive definite";
    return false;
  }
  if (!factorize_unified(model, sys)) {
    message = "the unified matrix is not positive definite";
    return false;
  }
  solve_factorized(model, sys, sys.b, sys.solution);
  return true;
}

SolverComparison compare_reduced_solvers(const SubspaceModel& model, UnifiedSystem& sys, int repeats) {
  SolverComparison c;
  c.dimension = model.dimension;
  c.blocks = sys.block.block_count();
  c.block_fill = sys.block.fill_blocks();
  c.block_factor_nonzeros = static_cast<long>(sys.block.factor_nonzeros());
  auto time_ms = [&](auto&& f) {
    std::vector<double> ms;
    for (int i = 0; i < repeats; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      f();
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    return median(ms);
  };
  VecX xb, xc, xl;
  c.block_ms = time_ms([&] {
    sys.block.factorize(sys.A);
    xb = sys.b;
    sys.block.solve(xb);
  });
  SparseCholesky chol(SparseBackend::Cholmod);
  SparseMat S = sys.A_sparse;
  for (int col = 0; col < S.outerSize(); ++col)
    for (SparseMat::InnerIterator it(S, col); it; ++it) it.valueRef() = sys.A(it.row(), col);
  chol.analyze(S);
  c.cholmod_ms = time_ms([&] {
    chol.factorize(S);
    xc = chol.solve(sys.b);
  });
  c.cholmod_factor_nonzeros = chol.factor_nonzeros();
  c.lu_ms = time_ms([&] { xl = Eigen::PartialPivLU<MatX>(sys.A).solve(sys.b); });
  c.max_difference = (xc - xb).cwiseAbs().maxCoeff() / std::max(xb.cwiseAbs().maxCoeff(), 1e-300);
  return c;
}

StepStatus UnifiedSolve::run(Registry& registry, const StepContext& ctx) {
  StepStatus status;
  const Vec3 g = registry.context<WorldSettings>().gravity;
  registry.view<Body, SubspaceModel, UnifiedSystem, StepForces, FemModel>().each(
      [&](Entity, Body& body, SubspaceModel& model, UnifiedSystem& sys, StepForces& forces, FemModel& fem) {
        std::string message;
        bool solved = solve_step(model, sys, message);
        if (!solved && !sys.project_stiffness) {
          // The exact element stiffness made A indefinite (compressed or inverted elements):
          // redo this step's stiffness with the PSD projection, which keeps A definite.
          sys.project_stiffness = true;
          ++sys.projected_steps;
          auto domains = gather_domains(registry, model, *model.partition);
          evaluate_domain_elasticity(model, domains, true, true);
          evaluate_coupling(model, domains, true, true, sys);
          assemble_force_and_stiffness(model, domains, forces, g, true, sys);
          assemble_step_start(model, domains, fem.damping, ctx.h, sys);
          solved = solve_step(model, sys, message);
        }
        if (!solved && status.ok()) {
          status.set(StepFlag::FactorizationFailed);
          status.message = "unified_solve: body '" + body.name + "': " + message;
        }
      });
  return status;
}

}  // namespace quilt
