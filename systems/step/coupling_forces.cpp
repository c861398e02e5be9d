#include "systems/step/coupling_forces.hpp"

#include "engine/fem/tet_kernel.hpp"

namespace quilt {

namespace {
constexpr int kCouplingChunk = 128;
}

void init_coupling_chunks(const SubspaceModel& model, UnifiedSystem& sys) {
  sys.coupling.clear();
  for (int g = 0; g < static_cast<int>(model.groups.size()); ++g) {
    const CouplingGroup& grp = model.groups[g];
    for (int b = 0; b < grp.item_count(); b += kCouplingChunk) {
      CouplingChunk c;
      c.group = g;
      c.begin = b;
      c.end = std::min(b + kCouplingChunk, grp.item_count());
      c.stiffness.setZero(grp.dimension, grp.dimension);
      c.force.setZero(grp.dimension);
      sys.coupling.push_back(std::move(c));
    }
  }
}

void evaluate_coupling(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                       bool stiffness, bool project, UnifiedSystem& sys) {
  const FemAssembly& fem = *model.assembly;
  const unsigned flags = kEnergy | kForce | (stiffness ? kStiffness | (project ? kProjectPsd : 0u) : 0u);
  const int chunks = static_cast<int>(sys.coupling.size());
#pragma omp parallel for schedule(dynamic, 1) if (chunks > 1)
  for (int ci = 0; ci < chunks; ++ci) {
    CouplingChunk& chunk = sys.coupling[ci];
    const CouplingGroup& grp = model.groups[chunk.group];
    chunk.force.setZero();
    if (stiffness) chunk.stiffness.setZero();
    chunk.energy = 0.0;
    chunk.clamped_elements = 0;
    MatX Ge = MatX::Zero(12, grp.dimension), KG(12, grp.dimension);
    auto local_pos = [&](int slot, int k) -> Vec3 {
      return domains[grp.owners[slot]].forces->local_positions.segment<3>(3 * k);
    };
    auto fill_rows = [&](int row, int slot, int k, const Vec3& xl) {
      const DomainRef& d = domains[grp.owners[slot]];
      velocity_map(d, k, xl, Ge.block(row, grp.owner_offset[slot], 3, d.nq));
    };
    const int n_elem = static_cast<int>(grp.elements.size());
    for (int item = chunk.begin; item < chunk.end; ++item) {
      if (item < n_elem) {
        const int t = grp.elements[item];
        Vec12 xe;
        Ge.setZero();
        for (int a = 0; a < 4; ++a) {
          const int slot = grp.slot[item][a], k = grp.local[item][a];
          const RigidFrame& fr = *domains[grp.owners[slot]].frame;
          const Vec3 xl = local_pos(slot, k);
          xe.segment<3>(3 * a) = fr.c + fr.R * xl;
          fill_rows(3 * a, slot, k, xl);
        }
        const ElementResult r = compute_element(fem.material, fem.rest[t], xe, flags);
        chunk.energy += r.energy;
        chunk.clamped_elements += r.clamped ? 1 : 0;
        chunk.force.noalias() += Ge.transpose() * r.force;
        if (stiffness) {
          KG.noalias() = r.stiffness * Ge;
          chunk.stiffness.noalias() += Ge.transpose() * KG;
        }
      } else {
        // Zero-length spring ½κ|x_a − x_b|²: f_a = −κ(x_a − x_b) = −f_b, K = κ[I −I; −I I].
        const auto& sp = grp.springs[item - n_elem];
        const RigidFrame& fa = *domains[grp.owners[sp[0]]].frame;
        const RigidFrame& fb = *domains[grp.owners[sp[2]]].frame;
        const Vec3 la = local_pos(sp[0], sp[1]), lb = local_pos(sp[2], sp[3]);
        const Vec3 gap = (fa.c + fa.R * la) - (fb.c + fb.R * lb);
        const double kappa = model.spring_stiffness;
        auto Gs = Ge.topRows<6>();
        Gs.setZero();
        fill_rows(0, sp[0], sp[1], la);
        fill_rows(3, sp[2], sp[3], lb);
        chunk.energy += 0.5 * kappa * gap.squaredNorm();
        const auto D = Gs.topRows<3>() - Gs.bottomRows<3>();  // d(gap)/dQ
        chunk.force.noalias() -= kappa * (D.transpose() * gap);
        if (stiffness) chunk.stiffness.noalias() += kappa * (D.transpose() * D);
      }
    }
  }
}

StepStatus CouplingForces::run(Registry& registry, const StepContext&) {
  StepStatus status;
  registry.view<SubspaceModel, UnifiedSystem>().each([&](Entity, SubspaceModel& model, UnifiedSystem& sys) {
    const auto domains = gather_domains(registry, model, *model.partition);
    evaluate_coupling(model, domains, true, sys.project_stiffness, sys);
    for (const auto& c : sys.coupling)
      if (c.clamped_elements > 0) status.set(StepFlag::ElementsClamped);
  });
  return status;
}

}  // namespace quilt
