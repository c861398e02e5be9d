#include "systems/step/fictitious_forces.hpp"

#include "systems/step/sleep.hpp"

namespace quilt {

void compute_fictitious_force(const SandwichData& s, const Vec3& w, const Vec3& wd,
                              const ReducedState& state, VecX& out) {
  // Each product goes straight into `out` (scalar × matrix × vector is one GEMV in Eigen), so
  // nothing is allocated once `out` has its size.
  const VecX& q = state.q;
  out.setZero(q.size());
  for (int a = 0; a < 3; ++a) {
    if (wd[a] != 0.0) {
      out -= wd[a] * s.s[a];
      out.noalias() -= wd[a] * (s.S[a] * q);
    }
    if (w[a] != 0.0) out.noalias() -= (2.0 * w[a]) * (s.S[a] * state.qd);
    for (int b = 0; b < 3; ++b) {
      const double ww = w[a] * w[b];
      if (ww != 0.0) {
        out -= ww * s.t[a][b];
        out.noalias() -= ww * (s.T[a][b] * q);
      }
    }
  }
}

void fictitious_velocity_jacobian(const DomainRef& d, InertiaModel inertia, const VecX& vertex_mass,
                                  Eigen::Ref<MatX> J, MatX* P) {
  J.setZero();
  if (P) P->setZero(d.nq, d.nq);
  if (d.nq == d.r) return;
  const int r = d.r;
  const SandwichData& s = *d.sandwich;
  const Mat3& R = d.frame->R;
  const Vec3 wg = d.frame->w;
  const Vec3 w = R.transpose() * wg;
  const Mat3 Wg = skew(wg);
  const VecX& q = d.reduced->q;
  const VecX& qd = d.reduced->qd;
  // Per-thread scratch (grown on the first step, then reused).
  thread_local VecX tmp;
  thread_local Eigen::Matrix<double, Eigen::Dynamic, 3> Jqw;
  tmp.resize(r);
  Jqw.resize(r, 3);
  // Deformation rows: −2 Σ_a ω̂_a S_a q̇ − Σ_ab ω̂_a ω̂_b (t_ab + T_ab q); Jqw = ∂/∂ω̂.
  auto Jqq = J.topLeftCorner(r, r);
  for (int a = 0; a < 3; ++a) Jqq -= (2.0 * w[a]) * s.S[a];
  for (int c = 0; c < 3; ++c) {
    tmp.noalias() = s.S[c] * qd;
    Jqw.col(c) = -2.0 * tmp;
    for (int b = 0; b < 3; ++b) {
      if (w[b] == 0.0) continue;
      Jqw.col(c) -= w[b] * (s.t[c][b] + s.t[b][c]);
      tmp.noalias() = s.T[c][b] * q;
      Jqw.col(c) -= w[b] * tmp;
      tmp.noalias() = s.T[b][c] * q;
      Jqw.col(c) -= w[b] * tmp;
    }
  }
  J.block(0, r + 3, r, 3).noalias() = Jqw * R.transpose();
  // δω̂ = Rᵀ[ω]× δθ under a turn of the frame.
  const Mat3 turn = R.transpose() * Wg;
  if (P) {
    auto Pqq = P->topLeftCorner(r, r);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        if (w[a] * w[b] != 0.0) Pqq -= (w[a] * w[b]) * s.T[a][b];
    P->block(0, r + 3, r, 3).noalias() = Jqw * turn;
  }
  // ω rows.
  if (inertia == InertiaModel::Paper) {
    const Mat3 I = R * d.info->rest_inertia * R.transpose();
    J.block<3, 3>(r + 3, r + 3) = -Wg * I + skew(I * wg);
    // −ω × (R J̄ Rᵀ) ω with R turned: δI = [δθ]×I − I[δθ]×.
    if (P) P->block<3, 3>(r + 3, r + 3) = Wg * skew(I * wg) - Wg * I * Wg;
    return;
  }
  Mat3 Jq;
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> B, dg_dqd, dg_dq;
  deformed_inertia(*d.info, s, q, Jq, B);
  dg_dqd.resize(3, r);
  dg_dqd.setZero();
  if (P) {
    dg_dq.resize(3, r);
    dg_dq.setZero();
  }
  // g = 2 Σ m x̃ × (ω̂ × u) + ω̂ × J(q) ω̂, F_ω = −R g.
  const Vec3 Jw = Jq * w;
  Vec3 g = w.cross(Jw);
  Mat3 dg_dw = skew(w) * Jq - skew(Jw);
  const Mat3 W = skew(w);
  const VecX& xl = d.forces->local_positions;
  const int n = static_cast<int>(d.info->vertices.size());
  for (int k = 0; k < n; ++k) {
    const double m = vertex_mass[d.info->vertices[k]];
    const auto Uk = d.basis->U.middleRows<3>(3 * k);
    const Vec3 x = xl.segment<3>(3 * k);
    const Vec3 u = Uk * qd;
    const Mat3 X = skew(x);
    dg_dw.noalias() -= (2.0 * m) * X * skew(u);
    dg_dqd.noalias() += ((2.0 * m) * X * W) * Uk;
    if (P) {
      const Vec3 a = w.cross(u);
      g += (2.0 * m) * x.cross(a);
      // ∂/∂x̃ of 2m x̃ × a and of ω̂ × (m(|x̃|²ω̂ − x̃ (x̃·ω̂))).
      const Mat3 D = m * (-2.0 * skew(a) + W * (2.0 * w * x.transpose() - x * w.transpose() - x.dot(w) * Mat3::Identity()));
      dg_dq.noalias() += D * Uk;
    }
  }
  J.block<3, 3>(r + 3, r + 3).noalias() = -R * dg_dw * R.transpose();
  J.block(r + 3, 0, 3, r).noalias() = -R * dg_dqd;
  if (P) {
    P->block<3, 3>(r + 3, r + 3) = skew(R * g) - R * dg_dw * turn;
    P->block(r + 3, 0, 3, r).noalias() = -R * dg_dq;
  }
}

StepStatus FictitiousForces::run(Access<reads, writes> registry, const StepContext& ctx) {
  const bool euler = registry.context<const WorldSettings>().inertia == InertiaModel::Paper;
  registry.view<const Domain, const RigidFrame, const ReducedState, const SandwichTerms, DomainForces>(kAwakeOnly).each(
      [&](Entity, const Domain&, const RigidFrame& frame, const ReducedState& state, const SandwichTerms& sandwich,
          DomainForces& out) {
        if (frame.anchored) {
          out.fictitious.setZero(state.q.size());
          return;
        }
        const Vec3 w = frame.R.transpose() * frame.w;
        const Vec3 wd = euler ? Vec3((w - frame.w_local_prev) / ctx.h) : Vec3::Zero();
        compute_fictitious_force(*sandwich.data, w, wd, state, out.fictitious);
      });
  return {};
}

}  // namespace quilt
