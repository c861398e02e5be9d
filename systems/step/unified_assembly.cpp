#include "systems/step/unified_assembly.hpp"
#include "systems/step/body_parallel.hpp"

#include <algorithm>

#include "quilt/world_settings.hpp"
#include "systems/step/cubature_evaluation.hpp"
#include "systems/step/fictitious_forces.hpp"
#include "systems/step/momentum_correction.hpp"
#include "systems/step/unified_pattern.hpp"

namespace quilt {

void init_unified_system(const SubspaceModel& model, UnifiedSystem& sys) {
  const int N = model.dimension;
  sys.A.setZero(N, N);
  sys.mass.setZero(N, N);
  sys.damping.setZero(N, N);
  sys.stiffness.setZero(N, N);
  sys.b.setZero(N);
  sys.force.setZero(N);
  sys.external.setZero(N);
  sys.velocity.setZero(N);
  sys.solution.setZero(N);
  sys.explicit_force.setZero(N);
  if (model.full_tangent) sys.fictitious_jacobian.setZero(N, N), sys.inertial_stiffness.setZero(N, N);
}

namespace {

// A full-space domain's U^T K U, from its values on K's pattern, added at its rows of M.
void add_full_space_stiffness(const DomainRef& d, MatX& M) {
  const DomainForces& f = *d.forces;
  const SparseMat& K = f.vertex_stiffness;
  for (int j = 0; j < K.outerSize(); ++j) {
    const int cj = f.dof_column[j];
    if (cj < 0) continue;
    for (int p = K.outerIndexPtr()[j]; p < K.outerIndexPtr()[j + 1]; ++p) {
      const int ci = f.dof_column[K.innerIndexPtr()[p]];
      if (ci >= 0) M(d.offset + ci, d.offset + cj) += f.dof_stiffness[p];
    }
  }
}

}  // namespace

void gather_velocity(const std::vector<DomainRef>& domains, VecX& Q) {
  for (const DomainRef& d : domains) {
    Q.segment(d.offset, d.r) = d.reduced->qd;
    if (d.nq > d.r) {
      Q.segment<3>(d.offset + d.r) = d.frame->v;
      Q.segment<3>(d.offset + d.r + 3) = d.frame->w;
    }
  }
}

void assemble_force_and_stiffness(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                                  const StepForces& forces, const Vec3& g, bool stiffness,
                                  UnifiedSystem& sys) {
  VecX& F = sys.force;
  VecX& Fe = sys.external;
  F.setZero();
  Fe.setZero();
  // The explicit terms (fictitious, gyroscopic) are evaluated once, at the step start; later
  // Newton iterations reuse them.
  const bool explicit_terms = stiffness && sys.newton_iterations == 0;
  if (explicit_terms) sys.explicit_force.setZero();
  if (explicit_terms) sys.full_step = model.full_tangent && forces.contacts.empty();
  const bool full = sys.full_step;
  if (explicit_terms && full) sys.fictitious_jacobian.setZero(), sys.inertial_stiffness.setZero();
  if (stiffness)
    for_each_piece(
        model, sys, [&](int r0, int nr, int c0, int nc) { sys.stiffness.block(r0, c0, nr, nc).setZero(); },
        [&](Eigen::Index i, int n) { std::fill_n(sys.stiffness.data() + i, n, 0.0); });
  if (stiffness && full) {
    if (sys.external_stiffness.rows() != model.dimension) sys.external_stiffness.resize(model.dimension, model.dimension);
    sys.external_stiffness.setZero();
  }
  for (std::size_t i = 0; i < domains.size(); ++i) {
    const DomainRef& d = domains[i];
    const RigidFrame& fr = *d.frame;
    const int o = d.offset, r = d.r;
    F.segment(o, r) = d.forces->internal;
    if (explicit_terms) sys.explicit_force.segment(o, r) = d.forces->fictitious;
    if (stiffness && d.info->full_space) add_full_space_stiffness(d, sys.stiffness);
    else if (stiffness) sys.stiffness.block(o, o, r, r) = d.forces->stiffness;
    // Gravity: G_kᵀ(m_k g) summed; Σ m_k U_k vanishes for a free domain, so its deformation
    // rows and torque are zero up to round-off, but an anchored domain's are not.
    const auto& mU = model.mass_basis_sum[i];
    Fe.segment(o, r).noalias() = mU.transpose() * (fr.R.transpose() * g);
    if (d.nq > r) {
      Fe.segment<3>(o + r) = d.info->mass * g;
      Fe.segment<3>(o + r + 3) = (fr.R * (mU * d.reduced->q)).cross(g);
      // Gyroscopic and velocity-dependent inertial terms of the ω rows.
      if (!explicit_terms) {
      } else if (model.inertia == InertiaModel::Paper) {
        const Mat3 I = fr.R * d.info->rest_inertia * fr.R.transpose();
        sys.explicit_force.segment<3>(o + r + 3) = -fr.w.cross(I * fr.w);
      } else {
        // −Σ m r × (2ω × R U q̇ + ω × (ω × r)) = −R (Σ m x̃ × (2ω̂ × u) + ω̂ × J(q) ω̂), u = U q̇.
        const Vec3 w = fr.R.transpose() * fr.w;
        Mat3 J;
        thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> B;  // per-thread scratch
        deformed_inertia(*d.info, *d.sandwich, d.reduced->q, J, B);
        Vec3 coriolis = Vec3::Zero();
        const VecX& xl = d.forces->local_positions;
        const int n = static_cast<int>(d.info->vertices.size());
        const VecX& m = model.vertex_mass;
        for (int k = 0; k < n; ++k) {
          const Vec3 u = d.basis->U.middleRows<3>(3 * k) * d.reduced->qd;
          const Vec3 x = xl.segment<3>(3 * k);
          coriolis += m[d.info->vertices[k]] * x.cross(w.cross(u));
        }
        sys.explicit_force.segment<3>(o + r + 3) = -fr.R * (2.0 * coriolis + w.cross(J * w));
      }
      if (explicit_terms && full) {
        thread_local MatX P;  // per-thread scratch
        fictitious_velocity_jacobian(d, model.inertia, model.vertex_mass,
                                     sys.fictitious_jacobian.block(o, o, d.nq, d.nq), &P);
        sys.inertial_stiffness.block(o, o, d.nq, d.nq) = -P;
      }
    }
  }
  // User point forces through G_kᵀ.
  // G, SG and Kc are per-thread scratch as wide as the widest domain (grown, never shrunk), used
  // through their leading nq columns: resizing per domain would allocate every step.
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> Gs, SGs;
  thread_local MatX Kcs;
  int widest = 0;
  for (const DomainRef& d : domains) widest = std::max(widest, d.nq);
  if (Gs.cols() < widest) {
    Gs.resize(3, widest);
    SGs.resize(3, widest);
    Kcs.resize(widest, widest);
  }
  if (!forces.point.empty()) {
    for (const VertexForce& pf : forces.point) {
      const int v = model.runtime_vertex.empty() ? pf.vertex : model.runtime_vertex[pf.vertex];
      const DomainRef& d = domains[model.partition->domain_of_vertex[v]];
      const int k = model.partition->local_index[v];
      auto G = Gs.leftCols(d.nq);
      G.setZero();
      // x̃ of this vertex from q (local_positions may hold only the rules' vertices).
      const Vec3 xl = rest_local(model.assembly->rest_x, *d.info, v) + d.basis->U.middleRows<3>(3 * k) * d.reduced->q;
      velocity_map(d, k, xl, G);
      Fe.segment(d.offset, d.nq).noalias() += G.transpose() * pf.force;
      if (stiffness && full) {
        add_geometric_stiffness(d, k, xl, pf.force, sys.stiffness.block(d.offset, d.offset, d.nq, d.nq));
        add_geometric_stiffness(d, k, xl, pf.force, sys.external_stiffness.block(d.offset, d.offset, d.nq, d.nq));
      }
    }
  }
  // Rigid contacts through G_k (DESIGN §2 "contact terms"): the normal spring on the surface
  // linearized at the step start, kₙ(d₀ − n·(x_k − x₀))n, plus D_k v_rigid, whose −D_k v_k part
  // is implicit in A through the damping. Counted as external work for the energy check.
  if (!forces.contacts.empty()) {
    if (explicit_terms) sys.contact_damping.setZero(model.dimension, model.dimension);
    if (stiffness) sys.contact_stiffness.setZero(model.dimension, model.dimension);
    const VecX& rest = model.assembly->rest_x;
    for (const VertexContact& c : forces.contacts) {
      const DomainRef& d = domains[static_cast<std::size_t>(c.domain)];
      const int v = model.runtime_vertex.empty() ? c.vertex : model.runtime_vertex[c.vertex];
      const Vec3 local = rest_local(rest, *d.info, v) + d.basis->U.middleRows<3>(3 * c.local) * d.reduced->q;
      const Vec3 x = d.frame->c + d.frame->R * local;
      // At the step start the spring is linear even for a speculative contact (d₀ < 0): the
      // solve then lands the point on the surface instead of letting it pass. A later Newton
      // trial that left the surface drops it.
      const double p = c.depth - c.normal.dot(x - c.x0);
      if (p <= 0 && !explicit_terms) continue;
      auto G = Gs.leftCols(d.nq);
      auto SG = SGs.leftCols(d.nq);
      auto Kc = Kcs.topLeftCorner(d.nq, d.nq);
      G.setZero();
      velocity_map(d, c.local, local, G);
      // A coupled rigid body's velocity is an unknown of the solve: its D u' term is there.
      const Vec3 f = c.kn * p * c.normal + (c.coupled ? Vec3::Zero() : Vec3(c.D * c.rigid_velocity));
      Fe.segment(d.offset, d.nq).noalias() += G.transpose() * f;
      if (stiffness) {
        const Mat3 S = c.kn * c.normal * c.normal.transpose();
        SG.noalias() = S * G;
        Kc.noalias() = G.transpose() * SG;
        sys.stiffness.block(d.offset, d.offset, d.nq, d.nq) += Kc;
        sys.contact_stiffness.block(d.offset, d.offset, d.nq, d.nq) += Kc;
        if (full) {
          // The contact force turning with the frame: part of the tangent, not of the spring
          // (contact_stiffness, which the energy check and the damping leave out, stays Gᵀ kₙnnᵀ G).
          sys.external_stiffness.block(d.offset, d.offset, d.nq, d.nq) += Kc;
          add_geometric_stiffness(d, c.local, local, f, sys.stiffness.block(d.offset, d.offset, d.nq, d.nq));
          add_geometric_stiffness(d, c.local, local, f, sys.external_stiffness.block(d.offset, d.offset, d.nq, d.nq));
        }
      }
      if (explicit_terms) {
        SG.noalias() = c.D * G;
        sys.contact_damping.block(d.offset, d.offset, d.nq, d.nq).noalias() += G.transpose() * SG;
      }
    }
  } else if (explicit_terms) {
    // Kept at their size (zero), so a body that touches now and then allocates nothing.
    if (sys.contact_damping.size() != 0) sys.contact_damping.setZero();
    if (sys.contact_stiffness.size() != 0) sys.contact_stiffness.setZero();
  }
  F += Fe + sys.explicit_force;
  // Between two subspace domains only the coupling groups write off the block diagonal, and
  // each group's block there is symmetric: a uniform rule's upper block (CouplingTerms::upper)
  // has its transpose below, an exact or full-space group's lower block is its upper one's
  // transpose (finish_group_stiffness, symmetrize). Where every group with two subspace owners
  // keeps its upper blocks only, those are summed above the diagonal and each lower block is
  // copied from its upper one once, after the groups: the same sums in the same order, so the
  // same bits, where adding each group's transpose read it strided (the octopus's 246 upper
  // group blocks, 166K values a step). A non-uniform group's blocks are not symmetric: each
  // group then adds its lower blocks itself.
  // (Only on the known pattern: analyze_unified_system runs when the body is made.)
  bool mirror = stiffness && sys.pattern_known;
  for (const CouplingTerms& c : sys.coupling) {
    if (!mirror || c.upper) continue;
    int subspace_owners = 0;
    for (int o : model.groups[c.group].owners) subspace_owners += domains[o].info->full_space ? 0 : 1;
    mirror = subspace_owners < 2;
  }
  // Coupling chunks, scattered in chunk order.
  for (const CouplingTerms& c : sys.coupling) {
    const CouplingGroup& grp = model.groups[c.group];
    for (std::size_t a = 0; a < grp.owners.size(); ++a) {
      const DomainRef& da = domains[grp.owners[a]];
      F.segment(da.offset, da.nq) += c.force.segment(grp.owner_offset[a], da.nq);
      if (!stiffness) continue;
      for (std::size_t b = 0; b < grp.owners.size(); ++b) {
        const DomainRef& db = domains[grp.owners[b]];
        const int oa = grp.owner_offset[a], ob = grp.owner_offset[b];
        if (!da.info->full_space && !db.info->full_space) {
          // A deferred group's blocks: project_deferred_coupling, below. An upper-only group's
          // lower block: added with its upper block's transpose.
          if (!c.deferred && !(c.upper && b < a)) {
            const auto src = c.stiffness.block(oa, ob, da.nq, db.nq);
            sys.stiffness.block(da.offset, db.offset, da.nq, db.nq) += src;
            if (c.upper && b > a && !mirror) sys.stiffness.block(db.offset, da.offset, db.nq, da.nq) += src.transpose();
          }
        } else if (!da.info->full_space || !db.info->full_space) {
          // A full-space owner's rows (or columns) of the group's own dofs; between two
          // full-space owners, below from c.full_stiffness.
          for (std::size_t k = 0; k < c.full_dofs.size(); ++k) {
            const int ci = c.full_dofs[k], row = c.full_dof_rows[k];
            if (da.info->full_space && ci >= oa && ci < oa + da.nq)
              sys.stiffness.row(row).segment(db.offset, db.nq) += c.stiffness.row(ci).segment(ob, db.nq);
            if (db.info->full_space && ci >= ob && ci < ob + db.nq)
              sys.stiffness.col(row).segment(da.offset, da.nq) += c.stiffness.col(ci).segment(oa, da.nq);
          }
        }
        if (full && a == b)
          sys.stiffness.block(da.offset, da.offset, da.nq, da.nq) +=
              c.geometric.block(grp.owner_offset[a], grp.owner_offset[a], da.nq, da.nq);
      }
    }
    if (stiffness)
      for (std::size_t p = 0; p < c.full_row.size(); ++p)
        if (c.full_row[p] >= 0) sys.stiffness(c.full_row[p], c.full_col[p]) += c.full_stiffness[p];
  }
  // The deferred groups' blocks, each block of the matrix by one task (in parallel).
  if (stiffness) project_deferred_coupling(model, domains, !mirror, sys);
  if (mirror)
    for (const auto& [i, j] : sys.blocks) {
      const DomainRef &di = domains[i], &dj = domains[j];
      if (i <= j || di.info->full_space || dj.info->full_space) continue;
      sys.stiffness.block(di.offset, dj.offset, di.nq, dj.nq) = sys.stiffness.block(dj.offset, di.offset, dj.nq, di.nq).transpose();
    }
}

namespace {

// Row (or column) blocks of the rigid rows of every free domain turned by D: M ← T M (or M Tᵀ)
// with T = blockdiag(I_r, D, D). Scratch is per thread, grown once.
void turn_rigid_rows(const std::vector<DomainRef>& domains, const Mat3& D, MatX& M) {
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> rows;
  rows.resize(3, M.cols());
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) continue;
    for (int k : {d.offset + d.r, d.offset + d.r + 3}) {
      rows.noalias() = D * M.middleRows<3>(k);
      M.middleRows<3>(k) = rows;
    }
  }
}
void turn_rigid_cols(const std::vector<DomainRef>& domains, const Mat3& D, MatX& M) {
  thread_local Eigen::Matrix<double, Eigen::Dynamic, 3> cols;
  cols.resize(M.rows(), 3);
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) continue;
    for (int k : {d.offset + d.r, d.offset + d.r + 3}) {
      cols.noalias() = M.middleCols<3>(k) * D.transpose();
      M.middleCols<3>(k) = cols;
    }
  }
}

}  // namespace

void assemble_predicted(const SubspaceModel& model, const std::vector<DomainRef>& domains, double h,
                        UnifiedSystem& sys) {
  // The step's own forces are linearised about the state the body's common rigid motion
  // reaches, s̃ = the start turned by Δ = exp(h[ω̄]×) about the centre of mass and moved by h v̄
  // (where advance_domains lands a rigidly moving body), instead of about the start itself:
  //   F(s') ≈ F(s̃) − K̃(s̃) h (Q' − Q̃),   F(s̃) = T F,  K̃(s̃) = T K̃ Tᵀ,  T = blockdiag(I, Δ, Δ),
  // by the forces' equivariance under a rigid turn (Q̃: the rigid motion's own velocities).
  // The linear solve then answers only for the motion relative to the rigid one, and a fast
  // spin no longer rides on the linearisation: about the start, the one step of the spinning
  // bar (3 domains, 10 rad/s, h = 1/60) left a residual larger than ‖b‖ and the bar blew up.
  // World-fixed forces (gravity, user forces, contacts) stay linearised at the start.
  const int N = model.dimension;
  const BodyMotion m = body_motion(domains);
  const Mat3 D = rotation_exp(h * m.w);
  thread_local MatX Kp, Jp;  // per-thread scratch: the inertial terms turned
  thread_local VecX Fp;
  MatX& Ke = sys.predicted_stiffness;
  VecX& Fe = sys.predicted_force;
  VecX& Qr = sys.predicted_velocity;
  Ke = sys.stiffness;
  Ke -= sys.external_stiffness;
  turn_rigid_rows(domains, D, Ke);
  turn_rigid_cols(domains, D, Ke);
  Kp = sys.inertial_stiffness;
  turn_rigid_rows(domains, D, Kp);
  turn_rigid_cols(domains, D, Kp);
  Kp += Ke;
  Jp = sys.fictitious_jacobian;
  turn_rigid_rows(domains, D, Jp);
  turn_rigid_cols(domains, D, Jp);
  auto turn_rigid = [&](VecX& v) {
    for (const DomainRef& d : domains) {
      if (d.nq == d.r) continue;
      v.segment<3>(d.offset + d.r) = D * v.segment<3>(d.offset + d.r);
      v.segment<3>(d.offset + d.r + 3) = D * v.segment<3>(d.offset + d.r + 3);
    }
  };
  Fe = sys.force;
  Fe -= sys.external;
  Fe -= sys.explicit_force;
  turn_rigid(Fe);
  Fp = sys.explicit_force;
  turn_rigid(Fp);
  Fp += Fe;
  sys.predicted = true;
  Qr.setZero(N);
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) continue;
    const Vec3 arm = D * (d.frame->c - m.com);
    Qr.segment<3>(d.offset + d.r) = m.v + m.w.cross(arm);
    Qr.segment<3>(d.offset + d.r + 3) = m.w;
  }
  sys.A = sys.mass + h * sys.damping;
  sys.A.noalias() += (h * h) * Kp;
  sys.A.noalias() += (h * h) * sys.external_stiffness;
  sys.A.noalias() -= h * Jp;
  sys.b.noalias() = sys.mass * sys.velocity;
  sys.b.noalias() += h * Fp;
  sys.b.noalias() += h * sys.external;
  sys.b.noalias() += (h * h) * (Kp * Qr);
  sys.b.noalias() -= h * (Jp * sys.velocity);
}

void assemble_step_start(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                         const RayleighDamping& damping, double h, UnifiedSystem& sys) {
  sys.predicted = false;
  thread_local MatX Mi;  // per-thread scratch, as large as the largest domain (grown, never shrunk)
  thread_local VecX MQ;
  // Only the diagonal blocks are ever written (each whole, by domain_mass_matrix). A domain
  // without rigid rows (anchored, full-space) has U^T M U = I: only its diagonal is written, since
  // the rest of its block stays zero (a full-space domain's block is (3n)², 10 MB on the octopus).
  int largest = 0;
  for (const DomainRef& d : domains) {
    if (d.nq == d.r) {
      sys.mass.block(d.offset, d.offset, d.nq, d.nq).diagonal().setOnes();
      continue;
    }
    domain_mass_matrix(d, model.inertia, sys.mass.block(d.offset, d.offset, d.nq, d.nq));
    largest = std::max(largest, d.nq);
  }
  if (Mi.rows() < largest) Mi.resize(largest, largest);
  if (MQ.size() < largest) MQ.resize(largest);
  gather_velocity(domains, sys.velocity);
  // Energy at the step start, for the stability check: exact kinetic energy ½QᵀGᵀMGQ
  // (whatever inertia the solve uses) plus the elastic energy the stages just evaluated.
  double kinetic = 0.0, elastic = 0.0;
  for (const DomainRef& d : domains) {
    const auto Qi = sys.velocity.segment(d.offset, d.nq);
    elastic += d.forces->energy;
    if (d.nq == d.r) {
      kinetic += 0.5 * Qi.dot(Qi);
      continue;
    }
    domain_mass_matrix(d, InertiaModel::Exact, Mi.topLeftCorner(d.nq, d.nq));
    MQ.head(d.nq).noalias() = Mi.topLeftCorner(d.nq, d.nq) * Qi;
    kinetic += 0.5 * Qi.dot(MQ.head(d.nq));
  }
  for (const CouplingTerms& c : sys.coupling) elastic += c.energy;
  sys.start_elastic = elastic;
  sys.start_energy = kinetic + elastic;
  sys.peak_energy = std::max(sys.peak_energy, sys.start_energy);
  if (sys.reference_energy < 0.0) {
    sys.reference_energy = sys.start_energy;
    sys.work_done = 0.0;
  }
  // Full-space domains and their groups linearised at their predicted positions x̃ = x + δ
  // (FullSpaceGuess::Predicted): f_P(x + hGQ') ≈ f_P(x̃) − K_P (hGQ' − δ), so the step's right
  // side gains h Gᵀ K_P δ, and its energy model the terms of predicted_elastic_energy.
  sys.linearised_elastic = elastic;
  sys.part_fd = sys.part_dkd = 0.0;
  if (sys.prediction.h != 0.0) {
    VecX& kd = sys.part_kd;
    if (kd.size() != model.dimension) kd.resize(model.dimension);
    kd.setZero();
    thread_local VecX delta_s, Kdelta_s;  // per-thread scratch, grown, never shrunk
    double at = 0.0, fd = 0.0, dkd = 0.0;
    // One predicted part (a full-space domain's own tets, or a group): δ = x̃ − x, K δ, and
    // its f·δ and δ·K δ; returns K δ (vertex space) for the caller to take through G.
    auto part = [&](const VecX& predicted, const VecX& start, const SparseMat& K, const VecX& f) {
      const Eigen::Index n = predicted.size();
      if (delta_s.size() < n) delta_s.resize(n), Kdelta_s.resize(n);
      auto delta = delta_s.head(n);
      auto Kdelta = Kdelta_s.head(n);
      delta = predicted - start;
      Kdelta.noalias() = K * delta;
      fd += f.dot(delta);
      dkd += delta.dot(Kdelta);
      return Kdelta;
    };
    for (const DomainRef& d : domains) {
      if (!d.info->full_space) {
        at += d.forces->energy;
        continue;
      }
      const DomainForces& f = *d.forces;
      at += f.linearised_energy;
      const auto Kdelta = part(f.local_positions, f.start_positions, f.vertex_stiffness, f.vertex_force);
      for (std::size_t j = 0; j < f.dof_column.size(); ++j)
        if (const int c = f.dof_column[j]; c >= 0) kd[d.offset + c] += f.dof_scale[j] * Kdelta[j];
    }
    for (const CouplingTerms& c : sys.coupling) {
      if (!c.predicted) {
        at += c.energy;
        continue;
      }
      at += c.linearised_energy;
      const CouplingGroup& grp = model.groups[c.group];
      const auto Kdelta = part(c.positions, c.start_positions, c.vertex_stiffness, c.vertex_force);
      for (int i = 0; i < grp.assembly->vertex_count; ++i) {
        const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
        const DomainRef& d = domains[grp.owners[slot]];
        if (!d.info->full_space) {
          kd.segment(d.offset, d.nq).noalias() +=
              c.G.block(3 * i, grp.owner_offset[slot], 3, d.nq).transpose() * Kdelta.segment<3>(3 * i);
          continue;
        }
        for (int a = 0; a < 3; ++a)
          if (const int col = d.forces->dof_column[3 * k + a]; col >= 0)
            kd[d.offset + col] += d.forces->dof_scale[3 * k + a] * Kdelta[3 * i + a];
      }
    }
    sys.linearised_elastic = at;
    sys.part_fd = fd;
    sys.part_dkd = dkd;
  }
  // β damps the body's own stiffness only: the contact springs are in sys.stiffness too, and
  // β K_contact would damp the body against a resting rigid body as if it were part of it.
  const double alpha = damping.alpha, beta = damping.beta;
  for_each_piece(
      model, sys,
      [&](int r0, int nr, int c0, int nc) {
        sys.damping.block(r0, c0, nr, nc) = alpha * sys.mass.block(r0, c0, nr, nc) + beta * sys.stiffness.block(r0, c0, nr, nc);
      },
      [&](Eigen::Index i, int n) {
        double* D = sys.damping.data() + i;
        const double *M = sys.mass.data() + i, *K = sys.stiffness.data() + i;
        for (int k = 0; k < n; ++k) D[k] = alpha * M[k] + beta * K[k];
      });
  // Contact terms lie in the diagonal domain blocks, inside the pattern.
  if (damping.beta != 0.0) {
    if (sys.full_step && sys.external_stiffness.size() != 0) sys.damping -= damping.beta * sys.external_stiffness;
    else if (sys.contact_stiffness.size() != 0)
      for_each_block(model, sys, [&](int r0, int nr, int c0, int nc) {
        sys.damping.block(r0, c0, nr, nc) -= damping.beta * sys.contact_stiffness.block(r0, c0, nr, nc);
      });
  }
  if (sys.contact_damping.size() != 0)
    for_each_block(model, sys, [&](int r0, int nr, int c0, int nc) {
      sys.damping.block(r0, c0, nr, nc) += sys.contact_damping.block(r0, c0, nr, nc);
    });
  if (model.common_motion == CommonMotion::AboutPrediction && sys.full_step) {
    assemble_predicted(model, domains, h, sys);
    return;
  }
  // Block by block: outside the pattern A stays zero (as it was made), and M̃ is block diagonal.
  const double h2 = h * h;
  for_each_piece(
      model, sys,
      [&](int r0, int nr, int c0, int nc) {
        sys.A.block(r0, c0, nr, nc) = sys.mass.block(r0, c0, nr, nc) + h * sys.damping.block(r0, c0, nr, nc) +
                                      h2 * sys.stiffness.block(r0, c0, nr, nc);
      },
      [&](Eigen::Index i, int n) {
        double* A = sys.A.data() + i;
        const double *M = sys.mass.data() + i, *D = sys.damping.data() + i, *K = sys.stiffness.data() + i;
        for (int k = 0; k < n; ++k) A[k] = M[k] + h * D[k] + h2 * K[k];
      });
  for (const DomainRef& d : domains) {
    if (d.nq == d.r)
      sys.b.segment(d.offset, d.nq) = sys.velocity.segment(d.offset, d.nq);
    else
      sys.b.segment(d.offset, d.nq).noalias() =
          sys.mass.block(d.offset, d.offset, d.nq, d.nq) * sys.velocity.segment(d.offset, d.nq);
  }
  sys.b += h * sys.force;
  if (sys.prediction.h != 0.0) sys.b += h * sys.part_kd;  // the predicted part (above)
  if (sys.full_step) {
    // The inertial terms linearised at the step-start velocities Q: F(Q') ≈ F(Q) + J (Q' − Q).
    sys.A -= h * sys.fictitious_jacobian;
    sys.A += (h * h) * sys.inertial_stiffness;
    sys.b.noalias() -= h * (sys.fictitious_jacobian * sys.velocity);
  }
}

StepStatus UnifiedAssembly::run(Access<reads, writes> registry, const StepContext& ctx) {
  const Vec3 g = registry.context<const WorldSettings>().gravity;
  return for_each_body_in_domains<UnifiedSystem, const StepForces, const FemModel>(
      registry, [&](Entity, const SubspaceModel& model, UnifiedSystem& sys, const StepForces& forces, const FemModel& fem) {
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        sys.newton_iterations = 0;
        sys.end_elastic_known = false;
        assemble_force_and_stiffness(model, domains, forces, g, true, sys);
        assemble_step_start(model, domains, fem.damping, ctx.h, sys);
        return StepStatus{};
      });
}

}  // namespace quilt
