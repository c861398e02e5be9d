#include "systems/step/coupling_forces.hpp"
#include "systems/step/body_parallel.hpp"

#include <algorithm>

#include "quilt/engine/math/symmetrize.hpp"
#include "quilt/engine/util/parallel.hpp"

#include "systems/step/cubature_evaluation.hpp"
#include "systems/step/domain_elasticity.hpp"

namespace quilt {

void init_coupling_terms(const SubspaceModel& model, UnifiedSystem& sys) {
  sys.coupling.clear();
  for (int g = 0; g < static_cast<int>(model.groups.size()); ++g) {
    const CouplingGroup& grp = model.groups[g];
    CouplingTerms c;
    c.group = g;
    c.stiffness.setZero(grp.dimension, grp.dimension);
    c.force.setZero(grp.dimension);
    if (model.full_tangent) c.geometric.setZero(grp.dimension, grp.dimension);
    if (grp.assembly) {
      const int n = grp.assembly->vertex_count;
      c.positions.setZero(3 * n);
      c.vertex_force.setZero(3 * n);
      c.vertex_stiffness = grp.assembly->pattern;
      c.G.setZero(3 * n, grp.dimension);
      c.KG.setZero(3 * n, grp.dimension);
    }
    sys.coupling.push_back(std::move(c));
  }
}

namespace {

// Zero-length springs ½κ|x_a − x_b|²: f_a = −κ(x_a − x_b) = −f_b, K = κ[I −I; −I I].
void add_springs(const SubspaceModel& model, const CouplingGroup& grp, const std::vector<DomainRef>& domains,
                 bool stiffness, CouplingTerms& c) {
  if (grp.springs.empty()) return;
  // Per-thread scratch, grown to the widest domain and group, never shrunk.
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> Ga_buffer, Gb_buffer, D_buffer, KD_buffer;
  int widest = 0;
  for (const DomainRef& d : domains) widest = std::max(widest, d.nq);
  if (Ga_buffer.cols() < widest) {
    Ga_buffer.resize(3, widest);
    Gb_buffer.resize(3, widest);
  }
  if (D_buffer.cols() < grp.dimension) {
    D_buffer.resize(3, grp.dimension);
    KD_buffer.resize(3, grp.dimension);
  }
  auto D = D_buffer.leftCols(grp.dimension);
  auto KD = KD_buffer.leftCols(grp.dimension);
  for (const auto& sp : grp.springs) {
    const DomainRef& da = domains[grp.owners[sp[0]]];
    const DomainRef& db = domains[grp.owners[sp[2]]];
    const Vec3 la = da.forces->local_positions.segment<3>(3 * sp[1]);
    const Vec3 lb = db.forces->local_positions.segment<3>(3 * sp[3]);
    const Vec3 gap = (da.frame->c + da.frame->R * la) - (db.frame->c + db.frame->R * lb);
    auto Ga = Ga_buffer.leftCols(da.nq);
    auto Gb = Gb_buffer.leftCols(db.nq);
    Ga.setZero();
    Gb.setZero();
    velocity_map(da, sp[1], la, Ga);
    velocity_map(db, sp[3], lb, Gb);
    D.setZero();
    D.middleCols(grp.owner_offset[sp[0]], da.nq) += Ga;
    D.middleCols(grp.owner_offset[sp[2]], db.nq) -= Gb;  // d(gap)/dQ
    const double kappa = model.spring_stiffness;
    c.energy += 0.5 * kappa * gap.squaredNorm();
    c.force.noalias() -= D.transpose() * Vec3(kappa * gap);
    if (stiffness) {
      KD = kappa * D;  // κ applied first: `κ (Dᵀ D)` would evaluate Dᵀ D into a heap temporary
      c.stiffness.noalias() += D.transpose() * KD;
      if (model.full_tangent) {
        const Vec3 fa = -kappa * gap;
        add_geometric_stiffness(da, sp[1], la, fa, c.geometric.block(grp.owner_offset[sp[0]], grp.owner_offset[sp[0]], da.nq, da.nq));
        add_geometric_stiffness(db, sp[3], lb, Vec3(-fa), c.geometric.block(grp.owner_offset[sp[2]], grp.owner_offset[sp[2]], db.nq, db.nq));
      }
    }
  }
}

}  // namespace

void evaluate_coupling(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                       bool stiffness, bool project, UnifiedSystem& sys) {
  const int groups = static_cast<int>(sys.coupling.size());
  std::size_t elements = 0;
  for (const CouplingGroup& g : model.groups) elements += g.elements.size() + g.springs.size();
  // Across groups when there are several (each group's assembly then runs on one thread),
  // inside the one group's assembly otherwise; small layers on one thread (as for domains).
  for_each_index_dynamic(static_cast<int>(groups), groups > 1 && elements >= kParallelBodyElements / 4, [&](int gi) {
    CouplingTerms& c = sys.coupling[gi];
    const CouplingGroup& grp = model.groups[c.group];
    c.force.setZero();
    if (stiffness) c.stiffness.setZero();
    if (stiffness && model.full_tangent) c.geometric.setZero();
    c.energy = 0.0;
    c.clamped_elements = 0;
    // An empty rule (its training forces were all zero, e.g. an interface that never strained
    // in training) would apply no coupling at all however strained the layer is at runtime:
    // such a group is evaluated exactly (the load warns).
    if (grp.assembly && model.cubature && !model.cubature->group.empty() &&
        !model.cubature->group[c.group].elements.empty()) {
      evaluate_group_rule(model, domains, model.cubature->group[c.group], stiffness, project, c);
    } else if (grp.assembly) {
      fill_group_kinematics(grp, domains, c);
      const AssemblyStats st =
          stiffness ? compute_forces_and_stiffness(*grp.assembly, c.positions, c.vertex_force, c.vertex_stiffness, project)
                    : compute_elastic_forces(*grp.assembly, c.positions, c.vertex_force);
      c.energy = st.energy;
      c.clamped_elements = st.clamped_elements;
      c.force.noalias() = c.G.transpose() * c.vertex_force;
      if (stiffness) {
        // The vertex-pair blocks summed over the group's elements (sparse K), then Gᵀ K G
        // once, instead of G_eᵀ K_e G_e per element (DESIGN §5).
        c.KG.noalias() = c.vertex_stiffness * c.G;
        c.stiffness.noalias() = c.G.transpose().lazyProduct(c.KG);  // no GEMM buffers (domain_elasticity)
        symmetrize(c.stiffness);
        if (model.full_tangent) {
          for (int i = 0; i < grp.assembly->vertex_count; ++i) {
            const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
            const DomainRef& d = domains[grp.owners[slot]];
            const int o = grp.owner_offset[slot];
            add_geometric_stiffness(d, k, d.forces->local_positions.segment<3>(3 * k), c.vertex_force.segment<3>(3 * i),
                                    c.geometric.block(o, o, d.nq, d.nq));
          }
        }
      }
    }
    add_springs(model, grp, domains, stiffness, c);
  });
}

StepStatus CouplingForces::run(Registry& registry, const StepContext&) {
  return for_each_body_in_domains<UnifiedSystem>(registry, [&](Entity, SubspaceModel& model, UnifiedSystem& sys) {
    StepStatus status;
    thread_local std::vector<DomainRef> domains;
    gather_domains(registry, model, *model.partition, domains);
    evaluate_coupling(model, domains, true, sys.project_stiffness, sys);
    for (const auto& c : sys.coupling)
      if (c.clamped_elements > 0) status.set(StepFlag::ElementsClamped);
    return status;
  });
}

}  // namespace quilt
