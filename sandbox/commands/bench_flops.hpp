// Arithmetic of one step's stages for `quilt bench scene` and `quilt bench scaling`: what the
// kernels in systems/step/ execute (counted from the rules they evaluate, 2 flops a
// multiply-add) and DESIGN §5's bound for the same rules (2·12·12·r + 2·12·r² per cubature
// element), so the printed GFLOP/s say how close each stage runs to its arithmetic and how far
// the kernels' own work is from the bound. The constitutive model's own few hundred flops per
// element are not counted.
#pragma once
#include <algorithm>
#include <map>
#include <string>

#include <cstdio>

#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/scheduler.hpp"
#include "quilt/world.hpp"

namespace quilt::cli {

struct StageWork {
  double flops = 0;        ///< counted, per step
  double bound_flops = 0;  ///< DESIGN §5 for the same elements (0: no bound stated)
  long elements = 0;       ///< cubature (or exact) elements evaluated; vertices reconstructed
  /// Part of the work runs in another stage: the coupling's projections, in the assembly's
  /// ("other") when its groups defer them (CouplingTerms::deferred).
  bool with_other = false;
};

namespace detail {

// 12 × 12 element stiffness from ∂P/∂F (tet_kernel.cpp): 324 + 432 multiply-adds.
inline constexpr double kElementStiffnessMacs = 756;

inline double design_bound(double r) { return 2.0 * 12 * 12 * r + 2.0 * 12 * r * r; }

// One uniform interface rule (uniform_group_stiffness_fixed): per element its stiffness and
// force rows; then, from the kernel's own vertex pairs (CouplingTerms::pair_*: (a, b), b's owner
// at or after a's, summed over the rule's elements first), 9r per pair for K G's q columns (and
// the rigid columns' 3 × 3 sums), and per (row vertex, column owner) one rank-3 share of the
// r × r block and the rigid rows and columns.
inline double uniform_rule_macs(const CouplingGroup& grp, const SubspaceModel& m, const CouplingTerms& c,
                                const std::vector<int>& elements) {
  auto r_of = [&](int slot) { return double(m.modes[grp.owners[slot]]); };
  auto free_of = [&](int slot) { return m.size[grp.owners[slot]] > m.modes[grp.owners[slot]]; };
  double macs = 0;
  for (int e : elements) {
    macs += kElementStiffnessMacs;
    for (int a : grp.assembly->tets[e]) macs += 3 * r_of(grp.vertex_slot[a]);  // force rows
  }
  const int S = static_cast<int>(grp.owners.size());
  for (std::size_t i = 0; i < c.pair_rows.size(); ++i) {
    const int u = grp.vertex_slot[c.pair_rows[i]];
    const double ru = r_of(u);
    for (int w = u; w < S; ++w) {
      const int pairs = c.pair_begin[i * (S + 1) + w + 1] - c.pair_begin[i * (S + 1) + w];
      if (pairs == 0) continue;
      const double rw = r_of(w);
      macs += pairs * (9 * rw + (free_of(w) ? 36 : 0));
      macs += 3 * ru * rw;                     // q × q block
      if (free_of(w)) macs += 18 * ru;         // q × (v, ω)
      if (free_of(u)) macs += 12 * rw + (free_of(w) ? 108 : 0);
    }
  }
  return macs;
}

}  // namespace detail

/// Per stage name (as the systems declare it): counted and bound flops of one step of `m`.
/// `sys`: the body's UnifiedSystem after a step (the uniform rules' vertex pairs are built by
/// their first evaluation); a uniform rule not yet evaluated counts nothing.
inline std::map<std::string, StageWork> stage_work(const SubspaceModel& m, const UnifiedSystem& sys) {
  std::map<std::string, StageWork> out;
  const CubatureData* cub = m.cubature.get();
  const int domains = static_cast<int>(m.modes.size());
  StageWork& dom = out["domain dynamics"];
  for (int i = 0; i < domains; ++i) {
    const double r = m.modes[i];
    const FemAssembly& fem = *m.domain_assembly[i];
    if (cub && i < static_cast<int>(cub->domain.size()) && !cub->domain[i].elements.empty()) {
      const double n = static_cast<double>(cub->domain[i].elements.size());
      // domain_rule_fixed: Dᵀ vec(P), (∂P/∂F) D and Dᵀ((∂P/∂F) D) with D = ∂vec(F)/∂q (9 × r).
      dom.flops += n * 2.0 * (9 * r + 81 * r + 9 * r * r);
      dom.bound_flops += n * detail::design_bound(r);
      dom.elements += static_cast<long>(n);
    } else {
      // Every element's K_e into the sparse K, then Uᵀ(K U).
      const double ne = static_cast<double>(fem.tets.size()), nv = fem.vertex_count;
      dom.flops += 2.0 * (ne * detail::kElementStiffnessMacs + 144.0 * ne * r + 3 * nv * r * r);
      dom.elements += static_cast<long>(ne);
    }
  }
  StageWork& cpl = out["coupling"];
  for (std::size_t g = 0; g < m.groups.size(); ++g) {
    const CouplingGroup& grp = m.groups[g];
    if (!grp.assembly) continue;
    double rmax = 0;
    for (int o : grp.owners) rmax = std::max(rmax, double(m.modes[o]));
    const bool ruled = cub && g < cub->group.size() && !cub->group[g].elements.empty();
    const bool uniform = ruled && cub->group[g].component_weights.empty();
    const std::vector<int>* list = ruled ? &cub->group[g].elements : nullptr;
    const int n = list ? static_cast<int>(list->size()) : static_cast<int>(grp.assembly->tets.size());
    if (uniform && g < sys.coupling.size()) cpl.flops += 2.0 * detail::uniform_rule_macs(grp, m, sys.coupling[g], *list);
    if (g < sys.coupling.size() && sys.coupling[g].deferred) cpl.with_other = true;
    for (int j = 0; j < n; ++j) {
      if (!uniform) {
        const double dim = grp.dimension;  // dense 12 × dim G_e
        cpl.flops += 2.0 * (detail::kElementStiffnessMacs + 144.0 * dim + 12.0 * dim * dim);
      }
      if (ruled) cpl.bound_flops += detail::design_bound(rmax);
    }
    cpl.elements += n;
  }
  StageWork& rec = out["reconstruction"];
  double rmean = 0;
  for (int r : m.modes) rmean += r;
  rmean /= std::max(1, domains);
  const double nv = m.reconstruct == ReconstructMode::All ? double(m.assembly->vertex_count) : double(m.read_vertices.size());
  rec.flops = nv * (12.0 * rmean + 48.0);  // U_k q, U_k q̇, two rotations and ω × ℓ
  rec.elements = static_cast<long>(nv);
  return out;
}

/// stage_work() summed over the world's bodies in domains.
inline std::map<std::string, StageWork> world_stage_work(World& world) {
  std::map<std::string, StageWork> total;
  for (const BodyId b : world.body_ids()) {
    const auto* model = world.registry().try_get<SubspaceModel>(world.entity(b));
    const auto* sys = world.registry().try_get<UnifiedSystem>(world.entity(b));
    if (!model || !sys) continue;
    for (const auto& [stage, w] : stage_work(*model, *sys)) {
      StageWork& t = total[stage];
      t.flops += w.flops, t.bound_flops += w.bound_flops, t.elements += w.elements;
      t.with_other = t.with_other || w.with_other;
    }
  }
  return total;
}

/// Per stage: median ms, counted MFLOP, achieved GFLOP/s, and DESIGN §5's bound in MFLOP with
/// the GFLOP/s the stage would need to do the bound's work in its median time.
inline void print_stage_rates(World& world) {
  const auto work = world_stage_work(world);
  if (work.empty()) return;
  std::printf("%-18s %10s %9s %11s %9s %11s %9s\n", "stage", "median ms", "items", "MFLOP/step", "GFLOP/s",
              "bound MFLOP", "bound ms*");
  const auto medians = world.scheduler().stage_medians();
  double other_ms = 0.0;
  for (const auto& [stage, ms] : medians)
    if (stage == "other") other_ms = ms;
  bool with_other = false;
  for (auto [stage, ms] : medians) {
    const auto it = work.find(stage);
    if (it == work.end() || it->second.flops == 0) continue;
    const StageWork& w = it->second;
    if (w.with_other) ms += other_ms, stage += "+other", with_other = true;
    const double gflops = ms > 0 ? w.flops / (ms * 1e6) : 0.0;
    // bound ms*: the bound's arithmetic at the stage's achieved rate.
    const double bound_ms = w.bound_flops > 0 && gflops > 0 ? w.bound_flops / (gflops * 1e6) : 0.0;
    std::printf("%-18s %10.3f %9ld %11.2f %9.2f %11.2f %9.3f\n", stage.c_str(), ms, w.elements, w.flops * 1e-6, gflops,
                w.bound_flops * 1e-6, bound_ms);
  }
  std::printf("(items: elements evaluated, vertices reconstructed; * DESIGN §5's 2·12·12·r + 2·12·r² flops per\n"
              " cubature element, at the stage's achieved rate)\n");
  if (with_other)
    std::printf("(coupling+other: the coupling's projections run in the assembly, Table 3's \"other\", which also\n"
                " holds the serial assembly: the rate is a lower bound)\n");
  std::printf("\n");
}

}  // namespace quilt::cli
