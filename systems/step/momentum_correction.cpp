#include "systems/step/momentum_correction.hpp"

#include <algorithm>
#include <cmath>


#include "systems/step/sleep.hpp"
#include "systems/step/state_update.hpp"
#include "systems/step/unified_assembly.hpp"

namespace quilt {

Vec3 domains_centre_of_mass(const std::vector<DomainRef>& domains) {
  Vec3 s = Vec3::Zero();
  double m = 0.0;
  for (const DomainRef& d : domains) {
    s += d.info->mass * d.frame->c;
    m += d.info->mass;
  }
  return m > 0.0 ? Vec3(s / m) : s;
}

Vec3 domains_angular_momentum(const std::vector<DomainRef>& domains, const VecX& Q, const Vec3& p,
                              Mat3* inertia) {
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> B;  // per-thread scratch, grown once
  Vec3 L = Vec3::Zero();
  if (inertia) inertia->setZero();
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) continue;
    const RigidFrame& fr = *d.frame;
    Mat3 J;
    deformed_inertia(*d.info, *d.sandwich, d.reduced->q, J, B);
    const auto qd = Q.segment(d.offset, d.r);
    const Vec3 v = Q.segment<3>(d.offset + d.r), w = Q.segment<3>(d.offset + d.r + 3);
    const Vec3 arm = fr.c - p;
    // Σ m r × ẋ about the domain's centre: the ω rows of the exact mass matrix times Q_i.
    L += d.info->mass * arm.cross(v) + fr.R * (J * (fr.R.transpose() * w) - B * qd);
    if (inertia)
      *inertia += d.info->mass * (arm.squaredNorm() * Mat3::Identity() - arm * arm.transpose()) +
                  fr.R * J * fr.R.transpose();
  }
  return L;
}

Vec3 domains_angular_momentum(const std::vector<DomainRef>& domains, const Vec3& p) {
  thread_local VecX Q;  // per-thread scratch
  int n = 0;
  for (const DomainRef& d : domains) n = std::max(n, d.offset + d.nq);
  Q.resize(n);
  gather_velocity(domains, Q);
  return domains_angular_momentum(domains, Q, p, nullptr);
}

BodyMotion body_motion(const std::vector<DomainRef>& domains, const VecX& Q) {
  BodyMotion m;
  double mass = 0.0;
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) continue;
    mass += d.info->mass;
    m.com += d.info->mass * d.frame->c;
    m.v += d.info->mass * Q.segment<3>(d.offset + d.r);
  }
  if (!(mass > 0.0)) return m;
  m.com /= mass;
  m.v /= mass;
  Mat3 I;
  const Vec3 L = domains_angular_momentum(domains, Q, m.com, &I);
  m.w = I.ldlt().solve(L);
  if (!m.w.allFinite()) m.w.setZero();
  return m;
}

BodyMotion body_motion(const std::vector<DomainRef>& domains) {
  thread_local VecX Q;  // per-thread scratch
  int n = 0;
  for (const DomainRef& d : domains) n = std::max(n, d.offset + d.nq);
  Q.resize(n);
  gather_velocity(domains, Q);
  return body_motion(domains, Q);
}

Vec3 generalized_torque(const std::vector<DomainRef>& domains, const VecX& F, const Vec3& p) {
  Vec3 T = Vec3::Zero();
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) continue;
    T += F.segment<3>(d.offset + d.r + 3) + (d.frame->c - p).cross(F.segment<3>(d.offset + d.r));
  }
  return T;
}

namespace {

struct Trial {
  std::vector<RigidFrame> frames;
  std::vector<ReducedState> reduced;
  std::vector<DomainRef> domains;
  VecX Q, DQ;
  std::vector<Vec3> arms;
};

}  // namespace

StepStatus MomentumCorrection::run(Access<reads, writes> registry, const StepContext& ctx) {
  registry.view<const SubspaceModel, UnifiedSystem, const StepForces, const FemModel>(kAwakeOnly).each(
      [&](Entity, const SubspaceModel& model, UnifiedSystem& sys, const StepForces& forces, const FemModel& fem) {
        if (!model.conserve_angular_momentum) return;
        if (!sys.solution.allFinite()) return;  // the state update reports it
        const double h = ctx.h;
        const bool contact_step = !forces.contacts.empty();
        thread_local std::vector<DomainRef> domains;
        thread_local Trial t;  // per-thread scratch: a warm step allocates nothing
        gather_domains(registry, model, *model.partition, domains);
        t.frames.resize(domains.size());
        t.reduced.resize(domains.size());
        t.domains = domains;
        for (std::size_t i = 0; i < domains.size(); ++i) t.domains[i].bind_scratch(&t.frames[i], &t.reduced[i]);
        const Vec3 c0 = domains_centre_of_mass(domains);
        const Vec3 L0 = domains_angular_momentum(domains, c0);
        const bool damped = fem.damping.alpha != 0.0 || fem.damping.beta != 0.0;
        // The torque the step's non-internal forces exert about the centre of mass. On a contact
        // step the contact forces are fixed at the solve's velocities (ContactImpulses), so
        // every velocity-dependent term is taken there: F_ext − D̃Q′ − h K_c Q′ is, contact by
        // contact, the force f_k sent to Bullet, whose torque about c₀ is (x₀ − c₀) × f_k (G_k's
        // arm); the rigid body takes −f_k at x₀, so the pair exchanges angular momentum exactly.
        // The damping of the correction's own spin (α M̃ δω) is then left out of the target.
        Vec3 T_fixed = generalized_torque(domains, sys.external, c0);
        if (contact_step) {
          t.DQ.noalias() = sys.damping * sys.solution;
          T_fixed -= generalized_torque(domains, t.DQ, c0);
          if (sys.contact_stiffness.rows() == sys.solution.size()) {
            t.DQ.noalias() = sys.contact_stiffness * sys.solution;
            T_fixed -= h * generalized_torque(domains, t.DQ, c0);
          }
        }
        Mat3 I;
        domains_angular_momentum(domains, sys.solution, c0, &I);
        const CommonMotion motion = step_motion(model, sys);
        const BodyMotion start = motion == CommonMotion::AboutPrediction ? body_motion(domains) : BodyMotion{};
        t.arms.resize(domains.size());
        for (std::size_t i = 0; i < domains.size(); ++i) t.arms[i] = domains[i].frame->c - c0;
        // The body's angular momentum about its centre of mass after the state update with the
        // common spin δω added (Q = Q′ + C δω), and the target it should equal.
        Vec3 target = Vec3::Zero();
        auto L_after = [&](const Vec3& dw) {
          t.Q = sys.solution;
          for (std::size_t i = 0; i < domains.size(); ++i) {
            const DomainRef& d = domains[i];
            t.Q.segment<3>(d.offset + d.r) += dw.cross(t.arms[i]);
            t.Q.segment<3>(d.offset + d.r + 3) += dw;
          }
          target = L0 + h * T_fixed;
          if (damped && !contact_step) {
            t.DQ.noalias() = sys.damping * t.Q;
            target -= h * generalized_torque(domains, t.DQ, c0);
          }
          for (std::size_t i = 0; i < domains.size(); ++i) {
            t.frames[i] = *domains[i].frame;
            t.reduced[i].q = domains[i].reduced->q;  // assignment keeps the trial's storage
            t.reduced[i].qd = domains[i].reduced->qd;
          }
          advance_domains(t.domains, t.Q, h, motion, StateWrite::scratch(), &start);
          return domains_angular_momentum(t.domains, domains_centre_of_mass(t.domains));
        };
        const Vec3 L_solve = L_after(Vec3::Zero());
        const double scale = std::max({L0.norm(), target.norm(), L_solve.norm()});
        if (!(scale > 0.0) || !L_solve.allFinite()) return;  // nothing spins: nothing to keep
        // The velocity field δω × a of the spin is taken with the arms a where the step leaves the
        // domains: it is the velocity they carry into the next step, and a spin velocity off the
        // tangent there has a radial part that moves them off their orbit. Measured on the bar
        // (3 domains × 20 modes with spin modes, 10 rad/s, h = 1/60), time-averaged stretch
        // against the full-space steady state: end arms −0.1%, arms at the step's midpoint
        // +12.4% (δω × a then points hω/2 outward and pushed the domains out every step; with
        // the paper's pool alone the midpoint had looked best, +2.1%, only because that pool's
        // own −10% cancelled it).
        {
          const Vec3 c1 = domains_centre_of_mass(t.domains);
          for (std::size_t i = 0; i < domains.size(); ++i) t.arms[i] = t.frames[i].c - c1;
        }
        const Eigen::LDLT<Mat3> I_ldlt(I);
        // The whole vector on a contact step and on a slow turn; |L| alone on a fast one, where
        // the restored tilt feeds the solve's two-step oscillation (measured: see the header).
        constexpr double kVectorTurn = 0.02;  // h|ω̄|, rad a step
        const Vec3 w_body = I_ldlt.solve(L0);
        if (contact_step || h * w_body.norm() <= kVectorTurn) {
          // Newton on δω with the inertia as its Jacobian (exact up to the frames' O(h|ω|) turn).
          Vec3 dw = Vec3::Zero(), res = L_solve - target;
          for (int it = 0; it < 8 && res.norm() > 1e-15 * scale; ++it) {
            dw -= I_ldlt.solve(res);
            res = L_after(dw) - target;
          }
          if (!res.allFinite() || res.norm() > 1e-9 * scale) return;  // not converged: leave Q′
          sys.solution = t.Q;
          return;
        }
        // δω = α n with n = I⁻¹L̂ (the rigid spin that adds momentum along L); f(α) is |L| after
        // the state update minus |L(t) + h T(F_ext − D̃Q)|.
        const Vec3 n = I_ldlt.solve(target.normalized());
        if (!n.allFinite()) return;
        auto f = [&](double alpha) { return L_after(alpha * n).norm() - target.norm(); };
        // |L| is linear in α up to the O(h|ω|) turn of the frames: L̂·(I n) = 1 gives the first
        // guess, secant steps the rest (two or three to round-off).
        double a0 = 0.0, f0 = L_solve.norm() - target.norm();
        double a1 = -f0, f1 = f(a1);
        for (int it = 0; it < 8 && std::abs(f1) > 1e-15 * scale && f1 != f0; ++it) {
          const double a2 = a1 - f1 * (a1 - a0) / (f1 - f0);
          a0 = a1, f0 = f1, a1 = a2, f1 = f(a1);
        }
        if (!std::isfinite(f1) || std::abs(f1) > 1e-9 * scale) return;  // not converged: leave Q'
        sys.solution = t.Q;  // the last residual's Q: Q' + C δω
      });
  return {};
}

}  // namespace quilt
