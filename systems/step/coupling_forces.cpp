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
      // c.G and c.vertex_stiffness are sized by the paths that fill them (fill_group_kinematics,
      // the full-space groups'): exact groups run through the rule kernels, which form neither.
      const int m = static_cast<int>(grp.assembly->tets.size());
      c.whole.elements.resize(static_cast<std::size_t>(m));
      for (int e = 0; e < m; ++e) c.whole.elements[static_cast<std::size_t>(e)] = e;
      c.whole.weights = VecX::Ones(m);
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

// c.full_dofs and c.full_dof_rows, once (the group's vertices never change).
void find_full_space_dofs(const CouplingGroup& grp, const std::vector<DomainRef>& domains, CouplingTerms& c) {
  if (!c.full_dofs.empty() || !grp.assembly) return;
  std::vector<std::pair<int, int>> dofs;
  for (int i = 0; i < grp.assembly->vertex_count; ++i) {
    const int slot = grp.vertex_slot[i];
    const DomainRef& d = domains[grp.owners[slot]];
    if (!d.info->full_space) continue;
    for (int a = 0; a < 3; ++a)
      if (const int col = d.forces->dof_column[3 * grp.vertex_local[i] + a]; col >= 0)
        dofs.emplace_back(grp.owner_offset[slot] + col, d.offset + col);
  }
  std::sort(dofs.begin(), dofs.end());
  for (const auto& [ci, row] : dofs) c.full_dofs.push_back(ci), c.full_dof_rows.push_back(row);
}

// A group with a full-space owner (issue 17): a full-space vertex's row of G is its three
// scaled unit columns and the group vector holds every dof of that domain, so Gᵀf and GᵀKG
// are gathered entry by entry from the sparse K (only the subspace owners' rows of G are
// formed) instead of the dense 3n_g × dim products, which grow with the domain squared.
void evaluate_full_space_group(const SubspaceModel& model, const CouplingGroup& grp, const std::vector<DomainRef>& domains,
                               bool stiffness, bool project, const FullSpacePrediction& prediction,
                               CouplingTerms& c) {
  const int n = grp.assembly->vertex_count;
  auto is_full = [&](int slot) { return domains[grp.owners[slot]].info->full_space; };
  if (c.G.rows() != 3 * n || c.G.cols() != grp.dimension) c.G.setZero(3 * n, grp.dimension);  // first use
  if (c.vertex_stiffness.nonZeros() != grp.assembly->pattern.nonZeros()) c.vertex_stiffness = grp.assembly->pattern;
  for (int i = 0; i < n; ++i) {
    const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
    const DomainRef& d = domains[grp.owners[slot]];
    const Vec3 xl = d.forces->local_positions.segment<3>(3 * k);
    c.positions.segment<3>(3 * i) = d.frame->c + d.frame->R * xl;
    if (!d.info->full_space) velocity_map(d, k, xl, c.G.block(3 * i, grp.owner_offset[slot], 3, d.nq));
  }
  if (prediction.h != 0.0) {
    // Every vertex at its predicted position (a full-space owner's local positions already
    // are): the group's tets are then linearised where the step's velocities alone would take
    // them, with no strain from moving only its full-space vertices. The start is kept.
    thread_local VecX Qs;  // per-thread scratch, as wide as the widest domain (grown, never shrunk)
    c.start_positions = c.positions;
    for (int i = 0; i < n; ++i) {
      const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
      const DomainRef& d = domains[grp.owners[slot]];
      if (d.info->full_space) {
        c.start_positions.segment<3>(3 * i) = d.frame->c + d.forces->start_positions.segment<3>(3 * k);
        continue;
      }
      if (Qs.size() < d.nq) Qs.resize(d.nq);
      auto Qd = Qs.head(d.nq);
      Qd.head(d.r) = d.reduced->qd;
      if (d.nq > d.r) Qd.segment<3>(d.r) = d.frame->v, Qd.segment<3>(d.r + 3) = d.frame->w;
      const Vec3 v = c.G.block(3 * i, grp.owner_offset[slot], 3, d.nq) * Qd;
      c.positions.segment<3>(3 * i) += prediction.offset(c.start_positions.segment<3>(3 * i), v);
    }
  }
  const AssemblyStats st =
      stiffness ? compute_forces_and_stiffness(*grp.assembly, c.positions, c.vertex_force, c.vertex_stiffness, project)
                : compute_elastic_forces(*grp.assembly, c.positions, c.vertex_force);
  c.energy = c.linearised_energy = st.energy;
  c.clamped_elements = st.clamped_elements;
  if (prediction.h != 0.0) c.energy = compute_elastic_energy(*grp.assembly, c.start_positions);
  // Per group dof: its column in the group vector and U's entry (full-space vertices), or −1
  // with the owner's offset and width (subspace vertices: a row of G there).
  auto full_column = [&](int dof, double& scale) {
    const int i = dof / 3, slot = grp.vertex_slot[i];
    const DomainRef& d = domains[grp.owners[slot]];
    if (!d.info->full_space) return -2;
    const int local = 3 * grp.vertex_local[i] + dof % 3;
    const int col = d.forces->dof_column[local];
    scale = d.forces->dof_scale[local];
    return col < 0 ? -1 : grp.owner_offset[slot] + col;
  };
  for (int dof = 0; dof < 3 * n; ++dof) {
    double s = 0.0;
    const int col = full_column(dof, s);
    if (col >= 0) {
      c.force[col] += s * c.vertex_force[dof];
    } else if (col == -2) {
      const int slot = grp.vertex_slot[dof / 3], off = grp.owner_offset[slot], nq = domains[grp.owners[slot]].nq;
      c.force.segment(off, nq) += c.vertex_force[dof] * c.G.row(dof).segment(off, nq).transpose();
    }
  }
  if (!stiffness) return;
  const SparseMat& K = c.vertex_stiffness;
  if (c.full_row.size() != static_cast<std::size_t>(K.nonZeros())) {
    // Where each entry of K lands between full-space dofs, once (the pattern is the group's).
    auto unified_row = [&](int dof) {
      double s = 0.0;
      const int col = full_column(dof, s);
      if (col < 0) return -1;
      const int slot = grp.vertex_slot[dof / 3];
      return domains[grp.owners[slot]].offset + col - grp.owner_offset[slot];
    };
    c.full_row.assign(static_cast<std::size_t>(K.nonZeros()), -1);
    c.full_col.assign(static_cast<std::size_t>(K.nonZeros()), -1);
    c.full_transpose = transpose_positions(K);
    c.full_stiffness.setZero(K.nonZeros());
    for (int j = 0; j < K.outerSize(); ++j)
      for (int p = K.outerIndexPtr()[j]; p < K.outerIndexPtr()[j + 1]; ++p) {
        const int i = K.innerIndexPtr()[p];
        const int ri = unified_row(i), rj = unified_row(j);
        if (ri < 0 || rj < 0) continue;
        c.full_row[p] = ri;
        c.full_col[p] = rj;
      }
  }
  const double* kv = K.valuePtr();
  for (int j = 0; j < K.outerSize(); ++j) {
    double sj = 0.0;
    const int cj = full_column(j, sj);
    if (cj == -1) continue;  // a pinned dof
    const int slot_j = grp.vertex_slot[j / 3], off_j = grp.owner_offset[slot_j], nq_j = domains[grp.owners[slot_j]].nq;
    for (SparseMat::InnerIterator it(K, j); it; ++it) {
      const int i = static_cast<int>(it.index());
      double si = 0.0;
      const int ci = full_column(i, si);
      if (ci == -1) continue;
      const int slot_i = grp.vertex_slot[i / 3], off_i = grp.owner_offset[slot_i], nq_i = domains[grp.owners[slot_i]].nq;
      const double k = it.value();
      if (ci >= 0 && cj >= 0) {
        // (s_i K_ij s_j + s_j K_ji s_i) / 2, as symmetrize() gave on the dense block.
        const int p = static_cast<int>(&it.value() - kv);
        const double a = si * k * sj;
        c.full_stiffness[p] = i == j ? a : 0.5 * (a + sj * kv[c.full_transpose[p]] * si);
      } else if (ci >= 0) {
        c.stiffness.row(ci).segment(off_j, nq_j) += (si * k) * c.G.row(j).segment(off_j, nq_j);
      } else if (cj >= 0) {
        c.stiffness.col(cj).segment(off_i, nq_i) += (k * sj) * c.G.row(i).segment(off_i, nq_i).transpose();
      } else {
        c.stiffness.block(off_i, off_j, nq_i, nq_j).noalias() +=
            (k * c.G.row(i).segment(off_i, nq_i).transpose()) * c.G.row(j).segment(off_j, nq_j);
      }
    }
  }
  // The dense blocks symmetrized pair by pair (the same bits as symmetrize() on the whole);
  // a full-space owner's rows through the group's own dofs (the rest are zero).
  const int owners = static_cast<int>(grp.owners.size());
  auto sym = [&](int i, int j) {
    const double m = 0.5 * (c.stiffness(i, j) + c.stiffness(j, i));
    c.stiffness(i, j) = m;
    c.stiffness(j, i) = m;
  };
  for (int a = 0; a < owners; ++a)
    for (int b = a; b < owners; ++b) {
      if (is_full(a) && is_full(b)) continue;
      const int oa = grp.owner_offset[a], ob = grp.owner_offset[b];
      const int na = domains[grp.owners[a]].nq, nb = domains[grp.owners[b]].nq;
      if (is_full(a) || is_full(b)) {
        const int of = is_full(a) ? oa : ob, nf = is_full(a) ? na : nb;
        const int os = is_full(a) ? ob : oa, ns = is_full(a) ? nb : na;
        for (int ci : c.full_dofs)
          if (ci >= of && ci < of + nf)
            for (int j = 0; j < ns; ++j) sym(ci, os + j);
        continue;
      }
      for (int j = 0; j < nb; ++j)
        for (int i = 0; i < (a == b ? j : na); ++i) sym(oa + i, ob + j);
    }
  if (model.full_tangent)
    for (int i = 0; i < n; ++i) {
      const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
      const DomainRef& d = domains[grp.owners[slot]];
      const int o = grp.owner_offset[slot];
      add_geometric_stiffness(d, k, d.forces->local_positions.segment<3>(3 * k), c.vertex_force.segment<3>(3 * i),
                              c.geometric.block(o, o, d.nq, d.nq));
    }
}

}  // namespace

void evaluate_coupling(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                       bool stiffness, bool project, UnifiedSystem& sys, const FullSpacePrediction& prediction,
                       bool defer) {
  const int groups = static_cast<int>(sys.coupling.size());
  std::size_t elements = 0;
  for (const CouplingGroup& g : model.groups) elements += g.elements.size() + g.springs.size();
  // Across groups when there are several (each group's assembly then runs on one thread),
  // inside the one group's assembly otherwise; small layers on one thread (as for domains).
  for_each_index_dynamic(static_cast<int>(groups), groups > 1 && elements >= kParallelBodyElements / 4, [&](int gi) {
    CouplingTerms& c = sys.coupling[gi];
    const CouplingGroup& grp = model.groups[c.group];
    c.force.setZero();
    const bool full_owner = grp.assembly && std::any_of(grp.owners.begin(), grp.owners.end(),
                                                        [&](int o) { return domains[o].info->full_space; });
    if (stiffness) c.upper = false;  // until a uniform rule's kernel writes the upper blocks alone
    // An empty rule (its training forces were all zero, e.g. an interface that never strained
    // in training) would apply no coupling at all however strained the layer is at runtime:
    // such a group is evaluated exactly (c.whole; the load warns).
    const ElementRule* rule = nullptr;
    if (grp.assembly && !full_owner)
      rule = model.cubature && !model.cubature->group.empty() && !model.cubature->group[c.group].elements.empty()
                 ? &model.cubature->group[c.group]
                 : &c.whole;
    // Its stiffness left to the assembly (CouplingTerms::deferred): a uniform rule at a
    // compiled r, no springs beside it.
    c.deferred = defer && stiffness && rule && rule->component_weights.empty() && grp.springs.empty() &&
                 uniform_group_fixed(grp, domains);
    if (stiffness && !full_owner) {
      if (!c.deferred) c.stiffness.setZero();
    } else if (stiffness) {
      // Every owner-pair block but the full-space ones, which stay zero (full_stiffness); with
      // one full-space owner, its rows and columns of the group's own dofs only.
      find_full_space_dofs(grp, domains, c);
      for (std::size_t a = 0; a < grp.owners.size(); ++a)
        for (std::size_t b = 0; b < grp.owners.size(); ++b) {
          const DomainRef &da = domains[grp.owners[a]], &db = domains[grp.owners[b]];
          const int oa = grp.owner_offset[a], ob = grp.owner_offset[b];
          if (da.info->full_space && db.info->full_space) continue;
          if (!da.info->full_space && !db.info->full_space) {
            c.stiffness.block(oa, ob, da.nq, db.nq).setZero();
            continue;
          }
          for (int ci : c.full_dofs) {
            if (da.info->full_space && ci >= oa && ci < oa + da.nq) c.stiffness.row(ci).segment(ob, db.nq).setZero();
            if (db.info->full_space && ci >= ob && ci < ob + db.nq) c.stiffness.col(ci).segment(oa, da.nq).setZero();
          }
        }
    }
    if (stiffness && model.full_tangent) c.geometric.setZero();
    c.energy = 0.0;
    c.clamped_elements = 0;
    c.predicted = full_owner && prediction.h != 0.0;
    // Exact forces (c.whole) run the uniform rule's kernels with every element at weight one.
    // They sum the elements' stiffness per vertex pair and project each row vertex once per
    // column owner; the sparse K times the dense 3n_g × dim G, then Gᵀ(KG), cost 9.8 ms of the
    // exact step of armadillo_101k at 11 × 20 (tests/physics/cubature_test.cpp keeps that
    // evaluation as the reference these kernels are checked against).
    if (full_owner)  // never given a rule (cubature_bake skips these groups)
      evaluate_full_space_group(model, grp, domains, stiffness, project, prediction, c);
    else if (rule)
      evaluate_group_rule(model, domains, *rule, stiffness, project, c);
    add_springs(model, grp, domains, stiffness, c);
  });
}

MatX full_group_stiffness(const CouplingTerms& c, const CouplingGroup& grp, const std::vector<DomainRef>& domains) {
  MatX H = c.stiffness;
  if (!c.upper) return H;
  for (std::size_t s = 0; s < grp.owners.size(); ++s)
    for (std::size_t t = s + 1; t < grp.owners.size(); ++t) {
      const int os = grp.owner_offset[s], ot = grp.owner_offset[t];
      const int ns = domains[grp.owners[s]].nq, nt = domains[grp.owners[t]].nq;
      H.block(ot, os, nt, ns) = H.block(os, ot, ns, nt).transpose();
    }
  return H;
}

StepStatus CouplingForces::run(Access<reads, writes> registry, const StepContext&) {
  return for_each_body_in_domains<UnifiedSystem>(registry, [&](Entity, const SubspaceModel& model, UnifiedSystem& sys) {
    StepStatus status;
    thread_local std::vector<DomainRef> domains;
    gather_domains(registry, model, *model.partition, domains);
    evaluate_coupling(model, domains, true, sys.project_stiffness, sys, sys.prediction, true);
    for (const auto& c : sys.coupling)
      if (c.clamped_elements > 0) status.set(StepFlag::ElementsClamped);
    return status;
  });
}

}  // namespace quilt
