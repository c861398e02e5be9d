#include "systems/step/fictitious_forces.hpp"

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

StepStatus FictitiousForces::run(Registry& registry, const StepContext& ctx) {
  const bool euler = registry.context<WorldSettings>().inertia == InertiaModel::Paper;
  registry.view<Domain, RigidFrame, ReducedState, SandwichTerms, DomainForces>().each(
      [&](Entity, Domain&, RigidFrame& frame, ReducedState& state, SandwichTerms& sandwich,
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
