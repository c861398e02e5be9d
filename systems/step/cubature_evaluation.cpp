#include "systems/step/cubature_evaluation.hpp"

#include "quilt/engine/math/symmetrize.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"

namespace quilt {

void evaluate_domain_rule(const SubspaceModel& model, int domain, const DomainRef& d, const ElementRule& rule,
                          bool stiffness, bool project) {
  DomainForces& out = *d.forces;
  const FemAssembly& fem = *model.domain_assembly[domain];
  const unsigned flags = kEnergy | kForce | (stiffness ? kStiffness | (project ? kProjectPsd : 0u) : 0u);
  out.internal.setZero(d.r);
  if (stiffness) out.stiffness.setZero(d.r, d.r);
  out.energy = 0.0;
  out.clamped_elements = out.inverted_elements = 0;
  // Per-thread scratch as wide as the widest domain (grown, never shrunk): no allocation per step.
  thread_local Eigen::Matrix<double, 12, Eigen::Dynamic> Ue_buffer, KU_buffer;
  if (Ue_buffer.cols() < d.r) {
    Ue_buffer.resize(12, d.r);
    KU_buffer.resize(12, d.r);
  }
  auto Ue = Ue_buffer.leftCols(d.r);
  auto KU = KU_buffer.leftCols(d.r);
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const double w = rule.weights[static_cast<Eigen::Index>(j)];
    const auto& tet = fem.tets[e];
    Vec12 xe;
    for (int a = 0; a < 4; ++a) {
      xe.segment<3>(3 * a) = out.local_positions.segment<3>(3 * tet[a]);
      Ue.middleRows<3>(3 * a) = d.basis->U.middleRows<3>(3 * tet[a]);
    }
    const ElementResult r = compute_element(fem.material, fem.rest[e], xe, flags);
    out.energy += w * r.energy;
    out.clamped_elements += r.clamped ? 1 : 0;
    out.internal.noalias() += w * (Ue.transpose() * r.force);
    if (stiffness) {
      KU.noalias() = r.stiffness * Ue;
      out.stiffness.noalias() += w * (Ue.transpose() * KU);
    }
  }
  if (stiffness) symmetrize(out.stiffness);
}

void fill_group_kinematics(const CouplingGroup& grp, const std::vector<DomainRef>& domains, CouplingTerms& c,
                           const std::vector<int>* vertices) {
  const int n = vertices ? static_cast<int>(vertices->size()) : grp.assembly->vertex_count;
  for (int j = 0; j < n; ++j) {
    const int i = vertices ? (*vertices)[j] : j;
    const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
    const DomainRef& d = domains[grp.owners[slot]];
    const Vec3 xl = d.forces->local_positions.segment<3>(3 * k);
    c.positions.segment<3>(3 * i) = d.frame->c + d.frame->R * xl;
    velocity_map(d, k, xl, c.G.block(3 * i, grp.owner_offset[slot], 3, d.nq));
  }
}

void evaluate_group_rule(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                         const ElementRule& rule, bool stiffness, bool project, CouplingTerms& c) {
  const CouplingGroup& grp = model.groups[c.group];
  const FemAssembly& fem = *grp.assembly;
  if (c.rule_of_vertices != &rule) {
    // Gathered once per rule (not per step): a rule touches a few of the group's vertices.
    std::vector<char> used(grp.assembly->vertex_count, 0);
    for (int e : rule.elements)
      for (int v : fem.tets[e]) used[v] = 1;
    c.rule_vertices.clear();
    for (int v = 0; v < grp.assembly->vertex_count; ++v)
      if (used[v]) c.rule_vertices.push_back(v);
    c.rule_of_vertices = &rule;
  }
  fill_group_kinematics(grp, domains, c, &c.rule_vertices);
  const unsigned flags = kEnergy | kForce | (stiffness ? kStiffness | (project ? kProjectPsd : 0u) : 0u);
  // Per-thread scratch as large as the largest group (grown, never shrunk).
  thread_local MatX Ge_buffer, KG_buffer, He_buffer;
  thread_local VecX row_weight_buffer;
  const int dim = grp.dimension;
  if (Ge_buffer.cols() < dim) {
    Ge_buffer.resize(12, dim);
    KG_buffer.resize(12, dim);
    He_buffer.resize(dim, dim);
    row_weight_buffer.resize(dim);
  }
  auto Ge = Ge_buffer.leftCols(dim);
  auto KG = KG_buffer.leftCols(dim);
  auto He = He_buffer.topLeftCorner(dim, dim);
  auto row_weight = row_weight_buffer.head(dim);
  const bool nonuniform = !rule.component_weights.empty();
  // The full tangent needs each rule vertex's weighted force (for the geometric terms); with
  // non-uniform weights the deformation rows and the rigid rows weigh it differently.
  const bool geometric = stiffness && model.full_tangent;
  if (geometric) {
    if (nonuniform && c.vertex_force_q.size() != c.vertex_force.size()) c.vertex_force_q.setZero(c.vertex_force.size());
    for (int v : c.rule_vertices) {
      c.vertex_force.segment<3>(3 * v).setZero();
      if (nonuniform) c.vertex_force_q.segment<3>(3 * v).setZero();
    }
  }
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const double w = rule.weights[static_cast<Eigen::Index>(j)];
    const auto& tet = fem.tets[e];
    Vec12 xe;
    for (int a = 0; a < 4; ++a) {
      xe.segment<3>(3 * a) = c.positions.segment<3>(3 * tet[a]);
      Ge.middleRows<3>(3 * a) = c.G.middleRows<3>(3 * tet[a]);
    }
    const ElementResult r = compute_element(fem.material, fem.rest[e], xe, flags);
    c.energy += w * r.energy;
    c.clamped_elements += r.clamped ? 1 : 0;
    if (geometric) {
      for (int a = 0; a < 4; ++a) {
        const int v = tet[a];
        if (!nonuniform) {
          c.vertex_force.segment<3>(3 * v) += w * r.force.segment<3>(3 * a);
          continue;
        }
        const int slot = grp.vertex_slot[v], o = grp.owner_offset[slot];
        const int modes = model.modes[grp.owners[slot]];
        const int nq = model.size[grp.owners[slot]];
        const auto& cw = rule.component_weights;
        const double wq = modes > 0 ? cw[rule.row_component[o]][static_cast<Eigen::Index>(j)] : 0.0;
        const double wr = nq > modes ? cw[rule.row_component[o + modes + 3]][static_cast<Eigen::Index>(j)] : 0.0;
        c.vertex_force_q.segment<3>(3 * v) += wq * r.force.segment<3>(3 * a);
        c.vertex_force.segment<3>(3 * v) += wr * r.force.segment<3>(3 * a);
      }
    }
    if (nonuniform) {
      // Row block of each component weighted by its own set: the stiffness is no longer
      // symmetric (the unified solve uses LU).
      for (int row = 0; row < grp.dimension; ++row)
        row_weight[row] = rule.component_weights[rule.row_component[row]][static_cast<Eigen::Index>(j)];
      c.force.noalias() += row_weight.cwiseProduct(Ge.transpose() * r.force);
      if (stiffness) {
        KG.noalias() = r.stiffness * Ge;
        He.noalias() = Ge.transpose() * KG;
        c.stiffness.noalias() += row_weight.asDiagonal() * He;
      }
      continue;
    }
    c.force.noalias() += w * (Ge.transpose() * r.force);
    if (stiffness) {
      KG.noalias() = r.stiffness * Ge;
      c.stiffness.noalias() += w * (Ge.transpose() * KG);
    }
  }
  if (stiffness && !nonuniform) symmetrize(c.stiffness);
  if (geometric) {
    for (int v : c.rule_vertices) {
      const int slot = grp.vertex_slot[v], k = grp.vertex_local[v];
      const DomainRef& d = domains[grp.owners[slot]];
      const int o = grp.owner_offset[slot];
      const Vec3 fr = c.vertex_force.segment<3>(3 * v);
      const Vec3 fq = nonuniform ? Vec3(c.vertex_force_q.segment<3>(3 * v)) : fr;
      add_geometric_stiffness(d, k, d.forces->local_positions.segment<3>(3 * k), fq, fr, c.geometric.block(o, o, d.nq, d.nq));
    }
  }
}

}  // namespace quilt
