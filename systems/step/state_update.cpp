#include "systems/step/state_update.hpp"

#include <cmath>

#include "quilt/world_settings.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/unified_assembly.hpp"
#include "systems/step/unified_solve.hpp"

namespace quilt {

void advance_domains(const std::vector<DomainRef>& domains, const VecX& Q, double h) {
  for (const DomainRef& d : domains) {
    RigidFrame& fr = *d.frame;
    ReducedState& s = *d.reduced;
    s.qd = Q.segment(d.offset, d.r);
    s.q += h * s.qd;
    if (d.nq == d.r) continue;
    fr.w_local_prev = fr.R.transpose() * fr.w;
    fr.v = Q.segment<3>(d.offset + d.r);
    fr.w = Q.segment<3>(d.offset + d.r + 3);
    fr.c += h * fr.v;
    fr.R = nearest_rotation(rotation_exp(h * fr.w) * fr.R);
  }
}

namespace {

// Which domain holds the first non-finite entry of Q (for the message).
int first_bad_domain(const std::vector<DomainRef>& domains, const VecX& Q) {
  for (std::size_t i = 0; i < domains.size(); ++i)
    if (!Q.segment(domains[i].offset, domains[i].nq).allFinite()) return static_cast<int>(i);
  return -1;
}

// ‖r‖ in the inverse diagonal mass metric (consistent units across q̇, v and ω rows).
double residual_norm(const UnifiedSystem& sys, const VecX& r) {
  double s = 0.0;
  for (Eigen::Index i = 0; i < r.size(); ++i) s += r[i] * r[i] / sys.mass(i, i);
  return std::sqrt(s);
}

}  // namespace

StepStatus ReducedNewton::run(Registry& registry, const StepContext& ctx) {
  const WorldSettings& settings = registry.context<WorldSettings>();
  StepStatus status;
  registry.view<Body, SubspaceModel, UnifiedSystem, StepForces, FemModel>().each(
      [&](Entity, Body& body, SubspaceModel& model, UnifiedSystem& sys, StepForces& forces, FemModel&) {
        sys.newton_iterations = 1;
        if (model.newton_iterations <= 1 || model.scheme == CouplingScheme::TwoStep || !status.ok()) return;
        const double h = ctx.h;
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        // Trial copies of the step-start state; the evaluation stages see them through `trial`.
        std::vector<RigidFrame> frames(domains.size());
        std::vector<ReducedState> reduced(domains.size());
        std::vector<DomainRef> trial = domains;
        for (std::size_t i = 0; i < domains.size(); ++i) {
          trial[i].frame = &frames[i];
          trial[i].reduced = &reduced[i];
        }
        const MatX MhD = sys.mass + h * sys.damping;
        auto residual_at = [&](const VecX& Q, bool stiffness, VecX& r) {
          for (std::size_t i = 0; i < domains.size(); ++i) {
            frames[i] = *domains[i].frame;
            reduced[i] = *domains[i].reduced;
          }
          advance_domains(trial, Q, h);
          evaluate_domain_elasticity(model, trial, stiffness, sys.project_stiffness);
          evaluate_coupling(model, trial, stiffness, sys.project_stiffness, sys);
          assemble_force_and_stiffness(model, trial, forces, settings.gravity, stiffness, sys);
          r.noalias() = MhD * Q;
          r.noalias() -= sys.mass * sys.velocity;
          r -= h * sys.force;
          return residual_norm(sys, r);
        };
        VecX& Q = sys.solution;
        VecX r(model.dimension), dQ(model.dimension), Qt(model.dimension), rt(model.dimension);
        const double r0 = residual_norm(sys, sys.b);  // ‖r(0)‖
        double rn = residual_at(Q, true, r);
        for (int it = 1; it < model.newton_iterations; ++it) {
          if (!std::isfinite(rn)) break;
          if (rn <= settings.newton_tolerance * r0) break;
          sys.A = MhD + (h * h) * sys.stiffness;
          if (!factorize_unified(model, sys)) {
            status.set(StepFlag::FactorizationFailed);
            status.message = "reduced_newton: body '" + body.name + "': the Newton matrix is not positive definite";
            return;
          }
          solve_factorized(model, sys, -r, dQ);
          double s = 1.0, rt_norm = 0.0;
          for (int ls = 0; ls < 6; ++ls, s *= 0.5) {
            Qt = Q + s * dQ;
            rt_norm = residual_at(Qt, false, rt);
            if (!settings.line_search || rt_norm < rn) break;
          }
          Q = Qt;
          ++sys.newton_iterations;
          // The stiffness for the next iteration at the accepted point.
          rn = it + 1 < model.newton_iterations ? residual_at(Q, true, r) : rt_norm;
        }
        sys.residual = r0 > 0 ? rn / r0 : 0.0;
        // The last evaluation was at the accepted Q: its energies are the step end's.
        double elastic = 0.0;
        for (const DomainRef& d : domains) elastic += d.forces->energy;
        for (const CouplingTerms& c : sys.coupling) elastic += c.energy;
        sys.end_elastic = elastic;
        sys.end_elastic_known = true;
      });
  return status;
}

StepStatus StateUpdate::run(Registry& registry, const StepContext& ctx) {
  StepStatus status;
  registry.view<Body, SubspaceModel, UnifiedSystem>().each(
      [&](Entity, Body& body, SubspaceModel& model, UnifiedSystem& sys) {
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        const int bad = first_bad_domain(domains, sys.solution);
        if (bad >= 0) {
          if (status.ok()) {
            status.set(StepFlag::NonFiniteState);
            status.message = "state_update: body '" + body.name + "', domain " + std::to_string(bad) +
                             ": non-finite velocity from the unified solve";
          }
          return;
        }
        advance_domains(domains, sys.solution, ctx.h);
      });
  return status;
}

}  // namespace quilt
