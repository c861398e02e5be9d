#include "systems/step/stability_check.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "quilt/world_settings.hpp"
#include "systems/step/sleep.hpp"
#include "systems/step/unified_assembly.hpp"
#include "systems/step/unified_pattern.hpp"

namespace quilt {

double kinetic_energy(const SubspaceModel& model, const std::vector<DomainRef>& domains) {
  double energy = 0.0;
  // Per-thread scratch as large as the largest domain (grown, never shrunk: domains differ in
  // size, and resizing back and forth would allocate every step).
  thread_local MatX M;
  thread_local VecX Q, MQ;
  Q.resize(model.dimension);
  gather_velocity(domains, Q);
  for (const DomainRef& d : domains) {
    const auto Qi = Q.segment(d.offset, d.nq);
    if (d.nq == d.r) {  // no rigid rows: U^T M U = I (assemble_step_start)
      energy += 0.5 * Qi.dot(Qi);
      continue;
    }
    if (M.rows() < d.nq) M.resize(d.nq, d.nq);
    if (MQ.size() < d.nq) MQ.resize(d.nq);
    domain_mass_matrix(d, InertiaModel::Exact, M.topLeftCorner(d.nq, d.nq));
    MQ.head(d.nq).noalias() = M.topLeftCorner(d.nq, d.nq) * Qi;
    energy += 0.5 * Qi.dot(MQ.head(d.nq));
  }
  return energy;
}

double predicted_elastic_energy(const SubspaceModel& model, const UnifiedSystem& sys, double h) {
  if (sys.predicted) {
    // Linearised about the predicted rigid motion (a rigid turn leaves Ψ as it is): only the
    // motion relative to it, Q' − Q̃, strains the body.
    thread_local VecX dev, Kd;  // per-thread scratch
    dev = sys.solution;
    dev -= sys.predicted_velocity;
    Kd.resize(dev.size());
    Kd.noalias() = sys.predicted_stiffness * dev;
    return sys.start_elastic - h * sys.predicted_force.dot(dev) + 0.5 * h * h * dev.dot(Kd);
  }
  // Ψ(x + hGQ') ≈ Ψ − h F_elᵀQ' + ½h² Q'ᵀK̃Q', F_el = F − F_ext − F_explicit. A part P
  // linearised at predicted positions x̃ = x + δ (full-space domains under
  // FullSpaceGuess::Predicted) has its own model Ψ_P(x̃) − f_P·(hGQ' − δ) + ½(hGQ' − δ)ᵀK_P(hGQ' − δ),
  // which adds f_P·δ − h Q'·Gᵀ K_P δ + ½ δ·K_P δ (with Ψ_P(x̃) in linearised_elastic).
  const VecX& Q = sys.solution;
  const double linear = sys.force.dot(Q) - sys.external.dot(Q) - sys.explicit_force.dot(Q);
  thread_local VecX KQ;  // per-thread scratch, grown on the first step
  pattern_product(model, sys, sys.stiffness, Q, KQ);
  double quadratic = Q.dot(KQ);
  // Contact springs are external (their force is in F_ext, their work counted as such).
  if (sys.contact_stiffness.size() != 0) {
    pattern_product(model, sys, sys.contact_stiffness, Q, KQ);
    quadratic -= Q.dot(KQ);
  }
  double part = 0.0;
  if (sys.prediction.h != 0.0) part = sys.part_fd - h * Q.dot(sys.part_kd) + 0.5 * sys.part_dkd;
  return sys.linearised_elastic - h * linear + 0.5 * h * h * quadratic + part;
}

StepStatus StabilityCheck::run(Access<reads, writes> registry, const StepContext& ctx) {
  StepStatus status;
  const double growth = registry.context<const WorldSettings>().max_energy_growth;
  registry.view<const Body, const SubspaceModel, UnifiedSystem>(kAwakeOnly).each(
      [&](Entity, const Body& body, const SubspaceModel& model, UnifiedSystem& sys) {
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        for (std::size_t i = 0; i < domains.size(); ++i) {
          const DomainRef& d = domains[i];
          if (!d.reduced->q.allFinite() || !d.frame->c.allFinite() || !d.frame->R.allFinite()) {
            if (status.ok()) {
              status.set(StepFlag::NonFiniteState);
              status.message = "stability_check: body '" + body.name + "', domain " + std::to_string(i) +
                               ": non-finite state";
            }
            return;
          }
          // A deformation many times the domain's own size is a blow-up whatever the energy
          // says (the two-step scheme's squashed bar left a box of 10 lengths with every step
          // passing the energy bounds). Since UᵀMU = I, ‖q‖/√m is the RMS vertex displacement.
          const double size = std::sqrt(d.info->rest_inertia.trace() / (2.0 * d.info->mass));
          const double rms = d.reduced->q.norm() / std::sqrt(d.info->mass);
          // A full-space domain's q is its world displacement (a cut-off piece falls far), not a
          // deformation: the energy bounds below stand for it.
          if (d.info->mass > 0.0 && rms > 10.0 * size && !d.info->full_space) {
            if (status.ok()) {
              status.set(StepFlag::EnergyJump);
              char buf[160];
              std::snprintf(buf, sizeof buf, ": deformed by %.3g m RMS, more than 10 times its size (%.3g m)", rms, size);
              status.message = "stability_check: body '" + body.name + "', domain " + std::to_string(i) + buf;
            }
            return;
          }
        }
        if (growth <= 0.0) return;
        const double kinetic_end = kinetic_energy(model, domains);
        // After Newton iterations F and K̃ belong to the end state, so the step-start model
        // no longer applies: use the energy evaluated there. (With the model, a bar spun at
        // 20 rad/s failed its first step with 2 or 3 iterations: 172 J → 427 J.)
        sys.end_energy = kinetic_end + (sys.end_elastic_known ? sys.end_elastic : predicted_elastic_energy(model, sys, ctx.h));
        const double work = ctx.h * sys.external.dot(sys.solution);
        const double gain = sys.end_energy - sys.start_energy - work;
        const double scale = std::max({sys.start_energy, 1e-3 * sys.peak_energy, 1e-12});
        // A second bound, on the kinetic energy alone: it can never exceed the energy the run
        // started from plus the work done on it since. The one-step bound above trusts the
        // quadratic elastic model, which a body released from a large squash outruns: measured,
        // a bar squashed to 20% with stable Neo-Hookean flew 36–145 lengths apart in 0.05 s with
        // every step passing it. And it lets a slow blow-up through, a few percent a step: a bar
        // spun at 30 rad/s in single steps (max_turn = 0) grew its energy ×1,300 over 1 s with
        // every step passing, also the kinetic bound while it was taken against the largest
        // energy held so far (which grew with it).
        const double budget = sys.reference_energy + std::max(0.0, sys.work_done + work);
        // The total too (a slow blow-up is mostly elastic), but never less than the kinetic part
        // alone: the quadratic model of Ψ' can go negative where it is outrun.
        const double held = std::max(kinetic_end, sys.end_energy);
        const bool runaway = held > (1.0 + growth) * budget + 1e-12;
        if (!std::isfinite(sys.end_energy) || gain > growth * scale || runaway) {
          // Name the domain moving fastest (kinetic energy), where the blow-up is.
          int worst = 0;
          double worst_energy = -1.0;
          for (std::size_t i = 0; i < domains.size(); ++i) {
            const double k = kinetic_energy(model, {domains[i]});
            if (k > worst_energy) worst_energy = k, worst = static_cast<int>(i);
          }
          if (status.ok()) {
            status.set(std::isfinite(sys.end_energy) ? StepFlag::EnergyJump : StepFlag::NonFiniteState);
            char buf[256];
            if (runaway && !(gain > growth * scale))
              std::snprintf(buf, sizeof buf, "%s energy %.6g J exceeds the energy the run started from (%.6g J) plus the work done on it since (%.3g J)",
                            held == kinetic_end ? "kinetic" : "total", held, sys.reference_energy, sys.work_done + work);
            else
              std::snprintf(buf, sizeof buf, "energy grew from %.6g J to %.6g J in one step (bound %.3g J beyond the external work %.3g J)",
                            sys.start_energy, sys.end_energy, growth * scale, work);
            status.message = "stability_check: body '" + body.name + "', domain " + std::to_string(worst) + ": " + buf;
          }
          return;
        }
        sys.work_done += work;
      });
  return status;
}

}  // namespace quilt
