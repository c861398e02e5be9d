#include "systems/step/state_update.hpp"

#include "systems/step/sleep.hpp"
#include "systems/step/body_parallel.hpp"

#include <cmath>

#include "quilt/world_settings.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/momentum_correction.hpp"
#include "systems/step/unified_assembly.hpp"
#include "systems/step/unified_pattern.hpp"
#include "systems/step/unified_solve.hpp"

namespace quilt {

void advance_domains(const std::vector<DomainRef>& domains, const VecX& Q, double h, CommonMotion common,
                     StateWrite write, const BodyMotion* start) {
  // The body's common rigid motion (centre-of-mass velocity v̄, ω̄ = I⁻¹L with exact inertia)
  // is integrated exactly, Δ = exp(h[ω̄]×) about the centre of mass c̄, and each domain's
  // motion relative to it linearly. Linearised about the prediction (the full tangent), the
  // rigid motion is the start's, the one the prediction used, and
  //   c' = c̄ + h v̄ + Δ(c − c̄) + h (v' − v̄ − ω̄ × Δ(c − c̄)),   R' = exp(h[ω' − ω̄]×) Δ R;
  // linearised about the start (the symmetric tangent), it is the solved velocities' own, and
  //   c' = c̄ + h v̄' + Δ'(c − c̄) + h (v' − v̄' − ω̄' × (c − c̄)),  R' = exp(h[ω']×) R
  // (measured on the bar below with the symmetric tangent: 0.62 of the spin kept; with the
  // start's rigid motion instead, 0.37 and the energy growing 4×). The paper's c' = c + h v', R' = exp(h[ω']×) R (kept for anchored
  // bodies; for one free domain it is the same) turns each domain about its own centre but moves
  // the centres on straight lines, which opens a gap of about (hω)²|c − c̄| a step between
  // neighbours of a spinning body, taken up by the coupling layer as strain: measured on the free
  // 1 m bar at 10 rad/s, h = 1/60, 3 domains: the layers held 1.39 cm of stretch (17× the
  // continuum's 0.083 cm), 680 J, and the bar kept 0.10 of its spin after 1 s.
  BodyMotion m;
  Mat3 turn = Mat3::Identity();
  if (common == CommonMotion::AboutPrediction) {
    m = start ? *start : body_motion(domains);
  } else if (common == CommonMotion::AboutStart) {
    m = body_motion(domains, Q);
  }
  if (common != CommonMotion::None) turn = rotation_exp(h * m.w);
  for (const DomainRef& d : domains) {
    RigidFrame& fr = write.frame(d);
    ReducedState& s = write.reduced(d);
    s.qd = Q.segment(d.offset, d.r);
    s.q += h * s.qd;
    if (d.nq == d.r) continue;
    fr.w_local_prev = fr.R.transpose() * fr.w;
    fr.v = Q.segment<3>(d.offset + d.r);
    fr.w = Q.segment<3>(d.offset + d.r + 3);
    if (common == CommonMotion::None) {
      fr.c += h * fr.v;
      fr.R = nearest_rotation(rotation_exp(h * fr.w) * fr.R);
      continue;
    }
    const Vec3 arm = fr.c - m.com, turned = turn * arm;
    if (common == CommonMotion::AboutPrediction) {
      fr.c = m.com + h * m.v + turned + h * (fr.v - m.v - m.w.cross(turned));
      fr.R = nearest_rotation(rotation_exp(h * (fr.w - m.w)) * turn * fr.R);
    } else {
      fr.c = m.com + h * m.v + turned + h * (fr.v - m.v - m.w.cross(arm));
      fr.R = nearest_rotation(rotation_exp(h * fr.w) * fr.R);
    }
  }
}

namespace {

// Which domain holds the first non-finite entry of Q (for the message).
int first_bad_domain(const std::vector<DomainRef>& domains, const VecX& Q) {
  for (std::size_t i = 0; i < domains.size(); ++i)
    if (!Q.segment(domains[i].offset, domains[i].nq).allFinite()) return static_cast<int>(i);
  return -1;
}

// One thread's Newton scratch (grown to the largest body, never shrunk): trial copies of the
// step-start state and the iteration's vectors, so a warm step with extra iterations
// allocates nothing.
struct NewtonScratch {
  std::vector<DomainRef> domains, trial;
  std::vector<RigidFrame> frames;
  std::vector<ReducedState> reduced;
  VecX Mv;
  VecX inertial_offset, r, minus_r, dQ, Qt, rt;
};

// ‖r‖ in the inverse diagonal mass metric (consistent units across q̇, v and ω rows).
double residual_norm(const UnifiedSystem& sys, const VecX& r) {
  double s = 0.0;
  for (Eigen::Index i = 0; i < r.size(); ++i) s += r[i] * r[i] / sys.mass(i, i);
  return std::sqrt(s);
}

}  // namespace

StepStatus ReducedNewton::run(Access<reads, writes> registry, const StepContext& ctx) {
  const WorldSettings& settings = registry.context<const WorldSettings>();
  StepStatus status;
  const WriteKey<DomainForces> forces_key = registry.key<DomainForces>();
  registry.view<const Body, const SubspaceModel, UnifiedSystem, const StepForces>(kAwakeOnly).each(
      [&](Entity, const Body& body, const SubspaceModel& model, UnifiedSystem& sys, const StepForces& forces) {
        sys.newton_iterations = 1;
        if (model.newton_iterations <= 1 || model.scheme == CouplingScheme::TwoStep || !status.ok()) return;
        const double h = ctx.h;
        thread_local NewtonScratch scratch;
        std::vector<DomainRef>& domains = scratch.domains;
        gather_domains(registry, model, *model.partition, domains);
        // Trial copies of the step-start state; the evaluation stages see them through `trial`.
        std::vector<RigidFrame>& frames = scratch.frames;
        std::vector<ReducedState>& reduced = scratch.reduced;
        std::vector<DomainRef>& trial = scratch.trial;
        frames.resize(domains.size());
        reduced.resize(domains.size());
        trial.assign(domains.begin(), domains.end());
        for (std::size_t i = 0; i < domains.size(); ++i) trial[i].bind_scratch(&frames[i], &reduced[i]);
        // With the full tangent the inertial terms are the step-start linearisation
        // F(Q0) + J (Q − Q0): their J part joins the linear operator, −hJ(−Q0) the constant.
        // M̃ + hD̃ on the system's pattern (zero outside it, as made): kept with the body, since
        // a scratch shared by bodies of one size could hold another pattern's entries.
        MatX& MhD = sys.newton_operator;
        VecX& inertial_offset = scratch.inertial_offset;
        if (MhD.rows() != model.dimension) MhD.setZero(model.dimension, model.dimension);
        if (sys.full_step) {
          MhD = sys.mass + h * sys.damping;
        } else {
          for_each_block(model, sys, [&](int r0, int nr, int c0, int nc) {
            MhD.block(r0, c0, nr, nc) = sys.mass.block(r0, c0, nr, nc) + h * sys.damping.block(r0, c0, nr, nc);
          });
        }
        inertial_offset.setZero(model.dimension);
        if (sys.full_step) {
          MhD -= h * sys.fictitious_jacobian;
          MhD += (h * h) * sys.inertial_stiffness;
          inertial_offset.noalias() = h * (sys.fictitious_jacobian * sys.velocity);
        }
        const CommonMotion motion = step_motion(model, sys);
        const BodyMotion start_motion = motion == CommonMotion::AboutPrediction ? body_motion(domains) : BodyMotion{};
        auto residual_at = [&](const VecX& Q, bool stiffness, VecX& r) {
          for (std::size_t i = 0; i < domains.size(); ++i) {
            frames[i] = *domains[i].frame;
            reduced[i] = *domains[i].reduced;
          }
          advance_domains(trial, Q, h, motion, StateWrite::scratch(), &start_motion);
          evaluate_domain_elasticity(model, trial, stiffness, sys.project_stiffness, forces_key);
          evaluate_coupling(model, trial, stiffness, sys.project_stiffness, sys, {}, true);
          assemble_force_and_stiffness(model, trial, forces, settings.gravity, stiffness, sys);
          if (sys.full_step) {
            r.noalias() = MhD * Q;
            r.noalias() -= sys.mass * sys.velocity;
          } else {
            pattern_product(model, sys, MhD, Q, r);
            pattern_product(model, sys, sys.mass, sys.velocity, scratch.Mv);
            r -= scratch.Mv;
          }
          r -= h * sys.force;
          r += inertial_offset;
          return residual_norm(sys, r);
        };
        VecX& Q = sys.solution;
        VecX &r = scratch.r, &minus_r = scratch.minus_r, &dQ = scratch.dQ, &Qt = scratch.Qt, &rt = scratch.rt;
        r.resize(model.dimension);
        minus_r.resize(model.dimension);
        dQ.resize(model.dimension);
        Qt.resize(model.dimension);
        rt.resize(model.dimension);
        const double r0 = residual_norm(sys, sys.b);  // ‖r(0)‖
        double rn = residual_at(Q, true, r);
        if (sys.newton_residuals.capacity() < static_cast<std::size_t>(model.newton_iterations))
          sys.newton_residuals.reserve(static_cast<std::size_t>(model.newton_iterations));  // once per body
        sys.newton_residuals.clear();
        sys.newton_residuals.push_back(r0 > 0 ? rn / r0 : 0.0);
        for (int it = 1; it < model.newton_iterations; ++it) {
          if (!std::isfinite(rn)) break;
          if (rn <= settings.newton_tolerance * r0) break;
          if (sys.full_step) {
            sys.A = MhD + (h * h) * sys.stiffness;
          } else {
            for_each_block(model, sys, [&](int r0, int nr, int c0, int nc) {
              sys.A.block(r0, c0, nr, nc) = MhD.block(r0, c0, nr, nc) + (h * h) * sys.stiffness.block(r0, c0, nr, nc);
            });
          }
          if (!factorize_unified(model, sys)) {
            status.set(StepFlag::FactorizationFailed);
            status.message = "reduced_newton: body '" + body.name + "': the Newton matrix could not be factorized";
            return;
          }
          minus_r = -r;
          solve_factorized(model, sys, minus_r, dQ);
          double s = 1.0, rt_norm = 0.0;
          for (int ls = 0; ls < 6; ++ls, s *= 0.5) {
            Qt = Q + s * dQ;
            rt_norm = residual_at(Qt, false, rt);
            if (!settings.line_search || rt_norm < rn) break;
          }
          Q = Qt;
          sys.newton_residuals.push_back(r0 > 0 ? rt_norm / r0 : 0.0);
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

StepStatus StateUpdate::run(Access<reads, writes> registry, const StepContext& ctx) {
  const StateWrite write(registry.key<RigidFrame>(), registry.key<ReducedState>());
  return for_each_body_in_domains<const Body, const UnifiedSystem>(
      registry, [&](Entity, const SubspaceModel& model, const Body& body, const UnifiedSystem& sys) {
        StepStatus status;
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        const int bad = first_bad_domain(domains, sys.solution);
        if (bad >= 0) {
          status.set(StepFlag::NonFiniteState);
          status.message = "state_update: body '" + body.name + "', domain " + std::to_string(bad) +
                           ": non-finite velocity from the unified solve";
          return status;
        }
        advance_domains(domains, sys.solution, ctx.h, step_motion(model, sys), write);
        return status;
      });
}

}  // namespace quilt
