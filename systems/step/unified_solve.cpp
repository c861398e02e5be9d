#include "systems/step/unified_solve.hpp"

#include "systems/step/sleep.hpp"
#include "systems/step/body_parallel.hpp"

#include "quilt/components/contact.hpp"
#include "quilt/engine/contact/rigid_world.hpp"

#include <chrono>
#include <algorithm>
#include <set>

#include <Eigen/Cholesky>

#include "quilt/components/body.hpp"
#include "quilt/engine/util/profile.hpp"
#include "quilt/world_settings.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/unified_assembly.hpp"
#include "systems/step/unified_pattern.hpp"

namespace quilt {

void analyze_unified_system(const SubspaceModel& model, UnifiedSystem& sys) {
  BlockPattern p;
  p.sizes = model.size;
  for (const CouplingGroup& g : model.groups)
    for (std::size_t a = 0; a < g.owners.size(); ++a)
      for (std::size_t b = a + 1; b < g.owners.size(); ++b) p.off_diagonal.emplace_back(g.owners[a], g.owners[b]);
  sys.block.analyze(p, BlockOrdering::MinimumDegree);

  // The same block pattern as a sparse matrix, for CHOLMOD (values are copied per step).
  std::set<std::pair<int, int>> blocks;
  for (int i = 0; i < static_cast<int>(model.size.size()); ++i) blocks.insert({i, i});
  for (const auto& [a, b] : p.off_diagonal) blocks.insert({a, b}), blocks.insert({b, a});
  sys.blocks.assign(blocks.begin(), blocks.end());
  // A full-space domain's block is sparse: its entries are those of K between vertices that
  // share a tet (own or coupling), and a coupling group joins the rows of its full-space
  // vertices to every column of a subspace owner (dense there) or to the other full-space
  // vertices of the group. The dense blocks stay whole.
  const PartitionData& part = *model.partition;
  auto full = [&](int d) { return part.domains[d].full_space; };
  // Column of U holding each of a full-space domain's local dofs (−1: pinned).
  std::vector<std::vector<int>> dof_column(model.size.size());
  VecX scale;
  for (std::size_t d = 0; d < model.size.size(); ++d)
    if (full(static_cast<int>(d))) full_space_dof_columns(MatX(model.basis_rows[d]), dof_column[d], scale);
  std::vector<Eigen::Triplet<double>> trip;
  // Rows (global) of the unknowns that (domain d, local vertex k) moves.
  auto vertex_rows = [&](int d, int k, std::vector<int>& rows) {
    rows.clear();
    if (!full(d)) {
      for (int i = 0; i < model.size[d]; ++i) rows.push_back(model.offset[d] + i);
      return;
    }
    for (int a = 0; a < 3; ++a)
      if (const int c = dof_column[d][3 * k + a]; c >= 0) rows.push_back(model.offset[d] + c);
  };
  std::vector<int> ra, rb;
  for (std::size_t d = 0; d < model.size.size(); ++d) {
    if (!full(static_cast<int>(d))) continue;
    for (const auto& t : model.domain_assembly[d]->tets)
      for (int a : t)
        for (int b : t) {
          vertex_rows(static_cast<int>(d), a, ra);
          vertex_rows(static_cast<int>(d), b, rb);
          for (int i : ra)
            for (int j : rb) trip.emplace_back(i, j, 1.0);
        }
  }
  for (const CouplingGroup& g : model.groups) {
    const bool any_full = std::any_of(g.owners.begin(), g.owners.end(), full);
    if (!any_full || !g.assembly) continue;
    for (const auto& t : g.assembly->tets)
      for (int a : t)
        for (int b : t) {
          const int da = g.owners[g.vertex_slot[a]], db = g.owners[g.vertex_slot[b]];
          if (!full(da) && !full(db)) continue;  // a dense block below
          vertex_rows(da, g.vertex_local[a], ra);
          vertex_rows(db, g.vertex_local[b], rb);
          for (int i : ra)
            for (int j : rb) trip.emplace_back(i, j, 1.0);
        }
  }
  for (const auto& [a, b] : blocks) {
    if (full(a) || full(b)) continue;
    for (int j = 0; j < model.size[b]; ++j)
      for (int i = 0; i < model.size[a]; ++i) trip.emplace_back(model.offset[a] + i, model.offset[b] + j, 1.0);
  }
  sys.A_sparse.resize(model.dimension, model.dimension);
  sys.A_sparse.setFromTriplets(trip.begin(), trip.end());
  sys.A_sparse.makeCompressed();
  // Wherever a full-space domain is involved the dense passes follow A's own pattern, in runs:
  // between two of them, and between one and a subspace domain, whose block has rows only for
  // the full-space vertices of their shared tets (on the octopus 105K of the 197K entries of
  // the pattern were such zeros while those blocks were held whole).
  sys.blocks.erase(std::remove_if(sys.blocks.begin(), sys.blocks.end(),
                                  [&](const std::pair<int, int>& p) { return full(p.first) || full(p.second); }),
                   sys.blocks.end());
  std::vector<char> full_dof(static_cast<std::size_t>(model.dimension), 0);
  for (std::size_t d = 0; d < model.size.size(); ++d)
    if (full(static_cast<int>(d))) std::fill_n(full_dof.begin() + model.offset[d], model.size[d], 1);
  sys.sparse_runs.clear();
  for (int c = 0; c < sys.A_sparse.outerSize(); ++c) {
    for (SparseMat::InnerIterator it(sys.A_sparse, c); it; ++it) {
      const int r = static_cast<int>(it.row());
      if (!full_dof[static_cast<std::size_t>(r)] && !full_dof[static_cast<std::size_t>(c)]) continue;
      if (!sys.sparse_runs.empty() && sys.sparse_runs.back().col == c &&
          sys.sparse_runs.back().row + sys.sparse_runs.back().count == r)
        ++sys.sparse_runs.back().count;
      else
        sys.sparse_runs.push_back({c, r, 1});
    }
  }
  sys.pattern_known = true;
  if (model.solver == ReducedSolver::Cholmod) sys.sparse.analyze(sys.A_sparse);
  if (model.solver == ReducedSolver::Schur) {
    SchurPattern sp;
    [[maybe_unused]] const bool ok = unified_schur_pattern(model, sys, sp);
    QUILT_ASSERT(ok, "analyze_unified_system: the Schur solver needs full-space domains after the subspace ones");
    sys.schur.analyze(sp);
  }
}

bool unified_schur_pattern(const SubspaceModel& model, const UnifiedSystem& sys, SchurPattern& p) {
  const PartitionData& part = *model.partition;
  auto full = [&](int d) { return part.domains[static_cast<std::size_t>(d)].full_space; };
  const int domains = static_cast<int>(model.size.size());
  int first = -1;
  for (int d = 0; d < domains; ++d) {
    if (full(d) && first < 0) first = d;
    if (!full(d) && first >= 0) return false;  // carve_full_space numbers them last
  }
  if (first <= 0 || !sys.pattern_known) return false;  // no full-space domain, or no subspace one
  const int nd = model.offset[static_cast<std::size_t>(first)];
  p.dense.sizes.assign(model.size.begin(), model.size.begin() + first);
  p.dense.off_diagonal.clear();
  p.coupled.clear();
  for (const auto& [a, b] : sys.blocks)
    if (!full(a) && !full(b) && a < b) p.dense.off_diagonal.emplace_back(a, b);
  // Subspace domains that share a coupling group with a full-space one (their pairs are runs).
  for (const CouplingGroup& g : model.groups)
    if (std::any_of(g.owners.begin(), g.owners.end(), full))
      for (int o : g.owners)
        if (!full(o)) p.coupled.push_back(o);
  p.sparse = sys.A_sparse.bottomRightCorner(model.dimension - nd, model.dimension - nd);
  return true;
}

bool factorize_unified(const SubspaceModel& model, UnifiedSystem& sys) {
  // A not symmetric (full tangent, non-uniform interface weights): the block LU in the block
  // Cholesky's order, or dense LU for the CHOLMOD comparison.
  if (model.asymmetric && (model.solver == ReducedSolver::Block || model.solver == ReducedSolver::Schur))
    return sys.block.factorize_lu(sys.A);
  if (model.asymmetric && model.solver == ReducedSolver::Cholmod) {
    sys.lu.compute(sys.A);
    return std::isfinite(sys.lu.rcond()) && sys.lu.rcond() > 1e-300;
  }
  switch (model.solver) {
    case ReducedSolver::Auto:  // resolved by make_subspace_body; never seen here
    case ReducedSolver::Block:
      return sys.block.factorize(sys.A);
    case ReducedSolver::Cholmod: {
      SparseMat& S = sys.A_sparse;
      for (int c = 0; c < S.outerSize(); ++c)
        for (SparseMat::InnerIterator it(S, c); it; ++it) it.valueRef() = sys.A(it.row(), c);
      return sys.sparse.factorize_analysed(S);  // A_sparse's pattern is the analysed one
    }
    case ReducedSolver::Schur:
      return sys.schur.factorize(sys.A);
    case ReducedSolver::Lu:
      sys.lu.compute(sys.A);
      return std::isfinite(sys.lu.rcond()) && sys.lu.rcond() > 1e-300;
  }
  return false;
}

void solve_factorized(const SubspaceModel& model, UnifiedSystem& sys, const VecX& rhs, VecX& x) {
  if (model.asymmetric && (model.solver == ReducedSolver::Block || model.solver == ReducedSolver::Schur)) {
    x = rhs;
    sys.block.solve_lu(x);
    return;
  }
  if (model.asymmetric && model.solver == ReducedSolver::Cholmod) {
    x = sys.lu.solve(rhs);
    return;
  }
  switch (model.solver) {
    case ReducedSolver::Auto:  // resolved by make_subspace_body; never seen here
    case ReducedSolver::Block:
      x = rhs;
      sys.block.solve(x);
      return;
    case ReducedSolver::Cholmod:
      x = sys.sparse.solve(rhs);
      return;
    case ReducedSolver::Schur:
      x = rhs;
      sys.schur.solve(x);
      return;
    case ReducedSolver::Lu:
      x = sys.lu.solve(rhs);
      return;
  }
}

namespace {

// Rigid rows first with the deformation held at its step-start velocity (q̇' = q̇ in this
// solve), then the deformation rows with the rigid velocities fixed: one block Gauss–Seidel
// sweep on A Q' = b from the step-start Q, two solves per step. What it drops is
// h² K_rq (q̇' − q̇), which vanishes with h as the paper says. Holding q̇' = 0 instead (our first
// reading of "assume the domain is rigid") drops h² K_rq q̇', which the stiff coupling layer
// makes grow as h falls: the free bent beam kept 45% / 4.5% / 0.3% of its energy after 0.5 s at
// h = 1/240, 1/1000, 1/4000 (one-step 74% / 92% / 98%); holding q̇ gives 50% / 92% / 98%.
bool solve_two_step(const SubspaceModel& model, UnifiedSystem& sys) {
  // Index lists, blocks and factorizations in per-thread scratch, so a warm step of one
  // two-step body allocates nothing (bodies of different sizes resize it in turn). The blocks
  // are gathered by hand: Eigen's indexed views evaluated their products into temporaries.
  // One diagonal block's factorization: LLT, or LU when A is not symmetric (non-uniform
  // interface weights; LLT reads one triangle only).
  struct BlockSolver {
    Eigen::LLT<MatX> llt;
    Eigen::PartialPivLU<MatX> lu;
    bool factor(const MatX& M, bool asymmetric) {
      if (!asymmetric) return llt.compute(M).info() == Eigen::Success;
      lu.compute(M);
      return lu.rcond() > 1e-300 && lu.matrixLU().allFinite();
    }
    void solve(VecX& x, bool asymmetric) const {
      if (asymmetric) x = lu.solve(x);
      else llt.solveInPlace(x);
    }
  };
  struct Scratch {
    std::vector<int> rigid, deform;
    MatX Arr, Aqq, Aqr;
    VecX V, bq;
    BlockSolver r, q;
  };
  thread_local Scratch t;
  t.rigid.clear();
  t.deform.clear();
  for (std::size_t i = 0; i < model.size.size(); ++i) {
    for (int k = 0; k < model.modes[i]; ++k) t.deform.push_back(model.offset[i] + k);
    for (int k = model.modes[i]; k < model.size[i]; ++k) t.rigid.push_back(model.offset[i] + k);
  }
  const auto& A = sys.A;
  const int nr = static_cast<int>(t.rigid.size()), nd = static_cast<int>(t.deform.size());
  t.V.resize(nr);
  t.V.setZero();
  if (nr > 0) {
    t.Arr.resize(nr, nr);
    for (int j = 0; j < nr; ++j)
      for (int i = 0; i < nr; ++i) t.Arr(i, j) = A(t.rigid[i], t.rigid[j]);
    if (!t.r.factor(t.Arr, model.asymmetric)) return false;
    // V = A_rr⁻¹ (b_r − A_rq q̇)
    for (int i = 0; i < nr; ++i) {
      double v = sys.b[t.rigid[i]];
      for (int j = 0; j < nd; ++j) v -= A(t.rigid[i], t.deform[j]) * sys.velocity[t.deform[j]];
      t.V[i] = v;
    }
    t.r.solve(t.V, model.asymmetric);
  }
  t.Aqq.resize(nd, nd);
  for (int j = 0; j < nd; ++j)
    for (int i = 0; i < nd; ++i) t.Aqq(i, j) = A(t.deform[i], t.deform[j]);
  if (!t.q.factor(t.Aqq, model.asymmetric)) return false;
  t.bq.resize(nd);
  for (int i = 0; i < nd; ++i) {
    double v = sys.b[t.deform[i]];
    for (int j = 0; j < nr; ++j) v -= A(t.deform[i], t.rigid[j]) * t.V[j];
    t.bq[i] = v;
  }
  t.q.solve(t.bq, model.asymmetric);
  for (int i = 0; i < nr; ++i) sys.solution[t.rigid[i]] = t.V[i];
  for (int i = 0; i < nd; ++i) sys.solution[t.deform[i]] = t.bq[i];
  return true;
}

}  // namespace

namespace {

/// Per-thread scratch of the contact solve, grown on demand and never shrunk, so a warm step
/// allocates nothing; views of the leading rows and columns are what the solve uses. It grows
/// when a body meets more rigid bodies (or a wider domain) than ever before.
struct ContactScratch {
  Eigen::Matrix<double, 3, Eigen::Dynamic> G, SG;
  MatX Kc, Dc, B, C, X, schur;
  VecX df, c_rhs, y, rhs, coupled;
  std::vector<int> slot, rigid;
  Eigen::LLT<MatX> llt;    // the Schur complement of the SPD coupled system is SPD
  Eigen::LDLT<MatX> ldlt;  // only if LLT finds it is not (round-off)

  void widen(int nq) {
    if (G.cols() < nq) {
      G.resize(3, nq);
      SG.resize(3, nq);
      Kc.resize(nq, nq);
      Dc.resize(nq, nq);
      df.resize(nq);
    }
  }
};

ContactScratch& contact_scratch() {
  thread_local ContactScratch s;
  return s;
}

}  // namespace

void couple_rigid_bodies(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                         const RigidWorld& world, const Vec3& g, double h, UnifiedSystem& sys,
                         std::vector<VertexContact>& contacts) {
  // The rigid bodies' velocities y = (v, ω) join the body's unknowns:
  //   [A  B] [Q']   [b]      B = −h Σ G_kᵀ S_k J_k,  S_k = h kₙ n nᵀ + D_k,  J_k = [I, −[x₀ − c]×],
  //   [Bᵀ C] [y'] = [c],     C = M_r + h Σ J_kᵀ S_k J_k,  c = M_r y + h(m g, 0) − h Σ J_kᵀ kₙ d₀ n,
  // solved by the Schur complement on the already factorized A: y' from (C − BᵀA⁻¹B) y' =
  // c − BᵀA⁻¹b, then Q' = A⁻¹b − A⁻¹B y'. Gyroscopic terms of the rigid bodies are left out.
  ContactScratch& s = contact_scratch();
  s.slot.assign(static_cast<std::size_t>(world.body_count()), -1);  // capacity kept
  s.rigid.clear();
  for (const VertexContact& c : contacts)
    if (c.coupled && s.slot[static_cast<std::size_t>(c.rigid)] < 0) {
      s.slot[static_cast<std::size_t>(c.rigid)] = static_cast<int>(s.rigid.size());
      s.rigid.push_back(c.rigid);
    }
  if (s.rigid.empty()) return;
  const int m = 6 * static_cast<int>(s.rigid.size());
  const int N = model.dimension;
  if (s.B.rows() < N || s.B.cols() < m) {
    s.B.resize(std::max<Eigen::Index>(s.B.rows(), N), std::max<Eigen::Index>(s.B.cols(), m));
    s.X.resize(s.B.rows(), s.B.cols());
  }
  if (s.C.rows() < m) {
    s.C.resize(m, m);
    s.c_rhs.resize(m);
    s.rhs.resize(m);
  }
  if (s.coupled.size() < N) s.coupled.resize(N);
  for (const DomainRef& d : domains) s.widen(d.nq);
  auto B = s.B.topLeftCorner(N, m);
  auto X = s.X.topLeftCorner(N, m);
  auto C = s.C.topLeftCorner(m, m);
  auto c_rhs = s.c_rhs.head(m);
  B.setZero();
  C.setZero();
  c_rhs.setZero();
  for (std::size_t j = 0; j < s.rigid.size(); ++j) {
    const RigidPose p = world.pose(s.rigid[j]);
    const double mass = world.mass(s.rigid[j]);
    const Mat3 I = world.world_inertia(s.rigid[j]);
    const int o = 6 * static_cast<int>(j);
    C.block<3, 3>(o, o) = mass * Mat3::Identity();
    C.block<3, 3>(o + 3, o + 3) = I;
    c_rhs.segment<3>(o) = mass * p.velocity + h * mass * g;
    c_rhs.segment<3>(o + 3) = I * p.angular_velocity;
  }
  Eigen::Matrix<double, 3, 6> J;
  const VecX& rest = model.assembly->rest_x;
  for (const VertexContact& c : contacts) {
    if (!c.coupled) continue;
    const DomainRef& d = domains[static_cast<std::size_t>(c.domain)];
    const int v = model.runtime_vertex.empty() ? c.vertex : model.runtime_vertex[c.vertex];
    const Vec3 local = rest_local(rest, *d.info, v) + d.basis->U.middleRows<3>(3 * c.local) * d.reduced->q;
    auto G = s.G.leftCols(d.nq);
    G.setZero();
    velocity_map(d, c.local, local, G);
    J.leftCols<3>().setIdentity();
    J.rightCols<3>() = -skew(c.rigid_arm);
    const Mat3 S = h * c.kn * c.normal * c.normal.transpose() + c.D;
    // h folded into the 3 × 6 factor: `h * (Gᵀ S J)` would evaluate the nq × 6 product into a
    // heap temporary before scaling it.
    const Eigen::Matrix<double, 3, 6> hSJ = h * (S * J);
    const int o = 6 * s.slot[static_cast<std::size_t>(c.rigid)];
    B.block(d.offset, o, d.nq, 6).noalias() -= G.transpose() * hSJ;
    C.block<6, 6>(o, o).noalias() += J.transpose() * hSJ;
    c_rhs.segment<6>(o).noalias() -= h * (J.transpose() * (c.kn * c.depth * c.normal));
  }
  sys.scratch_rhs.resize(N);  // per body: the size never changes after the first contact
  sys.scratch_x.resize(N);
  for (int k = 0; k < m; ++k) {
    sys.scratch_rhs = B.col(k);
    solve_factorized(model, sys, sys.scratch_rhs, sys.scratch_x);
    X.col(k) = sys.scratch_x;
  }
  s.schur.resize(m, m);  // reallocates only when the number of coupled rigid bodies changes
  s.schur = C;
  s.schur.noalias() -= B.transpose() * X;
  auto rhs = s.rhs.head(m);
  rhs = c_rhs;
  rhs.noalias() -= B.transpose() * sys.solution;
  s.y.resize(m);
  s.llt.compute(s.schur);
  if (s.llt.info() == Eigen::Success) {
    s.y = rhs;
    s.llt.solveInPlace(s.y);
  } else {
    s.ldlt.compute(s.schur);
    s.y = s.ldlt.solve(rhs);
  }
  sys.solution.noalias() -= X * s.y;
  // The contact terms that moved with the rigid bodies are external work for the energy check.
  // (Added to F as well, so F − F_ext stays the elastic force the check's energy model needs.)
  auto coupled_force = s.coupled.head(N);
  coupled_force.noalias() = B * s.y;
  coupled_force /= -h;
  sys.external += coupled_force;
  sys.force += coupled_force;
  for (VertexContact& c : contacts) {
    if (!c.coupled) continue;
    const auto yj = s.y.segment<6>(6 * s.slot[static_cast<std::size_t>(c.rigid)]);
    c.rigid_velocity_end = yj.head<3>() + yj.tail<3>().cross(c.rigid_arm);
  }
}

// One pass over the solved contacts (an active-set and Picard step):
//  * a contact whose solved normal force pulls (f_n < 0) is dropped: the linear spring would
//    otherwise yank the point onto a shape it does not reach, e.g. a sphere slowed by the
//    impact — measured: the kinetic energy of a bar and a 4.5 J sphere rose to 10 J;
//  * the others take η from the solved normal force and slip instead of the step-start
//    estimate kₙd₀, which misjudges the load of a point that is landing or bouncing.
// A and b are updated in place; returns whether anything changed.
bool refine_contacts(const SubspaceModel& model, const std::vector<DomainRef>& domains, double h,
                     UnifiedSystem& sys, std::vector<VertexContact>& contacts, double v_stick) {
  ContactScratch& s = contact_scratch();
  for (const DomainRef& d : domains) s.widen(d.nq);
  const VecX& rest = model.assembly->rest_x;
  bool changed = false;
  for (VertexContact& c : contacts) {
    if (c.kn == 0.0) continue;  // dropped in an earlier pass
    const DomainRef& d = domains[static_cast<std::size_t>(c.domain)];
    const int v = model.runtime_vertex.empty() ? c.vertex : model.runtime_vertex[c.vertex];
    const Vec3 local = rest_local(rest, *d.info, v) + d.basis->U.middleRows<3>(3 * c.local) * d.reduced->q;
    auto G = s.G.leftCols(d.nq);
    auto SG = s.SG.leftCols(d.nq);
    auto Kc = s.Kc.topLeftCorner(d.nq, d.nq);
    auto Dc = s.Dc.topLeftCorner(d.nq, d.nq);
    auto df = s.df.head(d.nq);
    G.setZero();
    velocity_map(d, c.local, local, G);
    const Vec3 vrel = G * sys.solution.segment(d.offset, d.nq) - c.rigid_velocity_end;
    const double fn = c.kn * (c.depth - h * c.normal.dot(vrel)) - c.cn * c.normal.dot(vrel);
    const Mat3 nn = c.normal * c.normal.transpose();
    if (fn < 0.0 && !c.attachment) {
      SG.noalias() = (c.kn * nn) * G;
      Kc.noalias() = G.transpose() * SG;
      SG.noalias() = c.D * G;
      Dc.noalias() = G.transpose() * SG;
      sys.A.block(d.offset, d.offset, d.nq, d.nq) -= (h * h) * Kc + h * Dc;
      sys.stiffness.block(d.offset, d.offset, d.nq, d.nq) -= Kc;
      sys.contact_stiffness.block(d.offset, d.offset, d.nq, d.nq) -= Kc;
      sys.damping.block(d.offset, d.offset, d.nq, d.nq) -= Dc;
      const Vec3 f0 = c.kn * c.depth * c.normal + (c.coupled ? Vec3::Zero() : Vec3(c.D * c.rigid_velocity));
      df.noalias() = G.transpose() * f0;
      sys.b.segment(d.offset, d.nq) -= h * df;
      sys.force.segment(d.offset, d.nq) -= df;
      sys.external.segment(d.offset, d.nq) -= df;
      c.kn = c.cn = c.mu = c.eta = 0.0;
      c.D.setZero();
      c.coupled = false;
      c.rigid_velocity_end = c.rigid_velocity;
      changed = true;
      continue;
    }
    if (c.mu == 0.0) continue;
    const Vec3 vt = vrel - c.normal * c.normal.dot(vrel);
    const double eta = c.mu * fn / std::max(vt.norm(), v_stick);
    const double de = eta - c.eta;
    if (std::abs(de) <= 1e-12 * std::max(eta, c.eta)) continue;
    const Mat3 P = Mat3::Identity() - nn;
    SG.noalias() = (de * P) * G;
    Dc.noalias() = G.transpose() * SG;  // dD
    sys.A.block(d.offset, d.offset, d.nq, d.nq) += h * Dc;
    sys.damping.block(d.offset, d.offset, d.nq, d.nq) += Dc;
    if (!c.coupled) {
      df.noalias() = G.transpose() * (de * (P * c.rigid_velocity));
      sys.b.segment(d.offset, d.nq) += h * df;
      sys.force.segment(d.offset, d.nq) += df;
      sys.external.segment(d.offset, d.nq) += df;
    }
    c.eta = eta;
    c.D += de * P;
    changed = true;
  }
  return changed;
}

bool solve_step(const SubspaceModel& model, UnifiedSystem& sys, std::string& message) {
  if (model.scheme == CouplingScheme::TwoStep) {
    if (solve_two_step(model, sys)) return true;
    message = "the two-step system is not positive definite";
    return false;
  }
  if (!factorize_unified(model, sys)) {
    message = model.asymmetric ? "the unified matrix is singular" : "the unified matrix is not positive definite";
    return false;
  }
  solve_factorized(model, sys, sys.b, sys.solution);
  return true;
}

SolverComparison compare_reduced_solvers(const SubspaceModel& model, UnifiedSystem& sys, int repeats) {
  SolverComparison c;
  c.dimension = model.dimension;
  c.blocks = sys.block.block_count();
  c.block_fill = sys.block.fill_blocks();
  c.block_factor_nonzeros = static_cast<long>(sys.block.factor_nonzeros());
  for_each_block(model, sys, [&](int, int nr, int, int nc) { c.pattern_entries += static_cast<long>(nr) * nc; });
  c.pattern_runs = static_cast<int>(sys.sparse_runs.size());
  for (const UnifiedSystem::ColumnRun& r : sys.sparse_runs) c.run_entries += r.count;
  auto time_ms = [&](auto&& f) {
    std::vector<double> ms;
    for (int i = 0; i < repeats; ++i) {
      const auto t0 = std::chrono::steady_clock::now();
      f();
      ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    return median(ms);
  };
  VecX xb, xc, xl;
  c.block_ms = time_ms([&] {
    sys.block.factorize(sys.A);
    xb = sys.b;
    sys.block.solve(xb);
  });
  SparseCholesky chol(SparseBackend::Cholmod);
  SparseMat S = sys.A_sparse;
  for (int col = 0; col < S.outerSize(); ++col)
    for (SparseMat::InnerIterator it(S, col); it; ++it) it.valueRef() = sys.A(it.row(), col);
  chol.analyze(S);
  c.cholmod_ms = time_ms([&] {
    chol.factorize(S);
    xc = chol.solve(sys.b);
  });
  c.cholmod_factor_nonzeros = chol.factor_nonzeros();
  c.lu_ms = time_ms([&] { xl = Eigen::PartialPivLU<MatX>(sys.A).solve(sys.b); });
  SchurPattern sp;
  if (unified_schur_pattern(model, sys, sp)) {
    SchurCholesky schur;
    schur.analyze(sp);
    VecX xs;
    c.schur_ms = time_ms([&] {
      schur.factorize(sys.A);
      xs = sys.b;
      schur.solve(xs);
    });
    c.schur_columns = schur.coupled_columns();
    c.schur_factor_nonzeros = schur.sparse_factor_nonzeros() + schur.block_factor_nonzeros();
    c.schur_difference = (xs - xb).cwiseAbs().maxCoeff() / std::max(xb.cwiseAbs().maxCoeff(), 1e-300);
  }
  c.max_difference = (xc - xb).cwiseAbs().maxCoeff() / std::max(xb.cwiseAbs().maxCoeff(), 1e-300);
  return c;
}

StepStatus UnifiedSolve::run(Access<reads, writes> registry, const StepContext& ctx) {
  const Vec3 g = registry.context<const WorldSettings>().gravity;
  const RigidScenery* scenery = registry.try_context<const RigidScenery>();
  // Bodies in contact couple through Bullet queries, kept on one thread.
  bool any_contact = false;
  registry.view<const SubspaceModel, const StepForces>(kAwakeOnly).each(
      [&](Entity, const SubspaceModel&, const StepForces& forces) { any_contact = any_contact || !forces.contacts.empty(); });
  return for_each_body_in_domains<const Body, UnifiedSystem, StepForces, const FemModel>(
      registry,
      [&](Entity entity, const SubspaceModel& model, const Body& body, UnifiedSystem& sys, StepForces& forces,
          const FemModel& fem) {
        StepStatus status;
        std::string message;
        bool solved = solve_step(model, sys, message);
        auto couple = [&] {
          if (!solved || forces.contacts.empty()) return;
          thread_local std::vector<DomainRef> domains;
          gather_domains(registry, model, *model.partition, domains);
          const RigidWorld* rigid = scenery ? scenery->world.get() : nullptr;
          if (!rigid) return;
          if (model.scheme == CouplingScheme::TwoStep) {
            couple_rigid_bodies(model, domains, *rigid, g, ctx.h, sys, forces.contacts);
            return;
          }
          const double v_stick = registry.get<const ContactProxies>(entity).settings.friction_velocity;
          // Up to three passes of solve → drop pulling contacts, update friction → re-solve.
          for (int pass = 0;; ++pass) {
            sys.external_before = sys.external;  // copies into the body's own scratch: no allocation
            sys.force_before = sys.force;
            couple_rigid_bodies(model, domains, *rigid, g, ctx.h, sys, forces.contacts);
            if (pass == 3) return;
            sys.external_solved = sys.external;
            sys.force_solved = sys.force;
            sys.external = sys.external_before;  // the coupled-force terms are rebuilt after a change
            sys.force = sys.force_before;
            if (!refine_contacts(model, domains, ctx.h, sys, forces.contacts, v_stick)) {
              sys.external = sys.external_solved;
              sys.force = sys.force_solved;
              return;
            }
            solved = solve_step(model, sys, message);
            if (!solved) return;
          }
        };
        if (!solved && !sys.project_stiffness) {
          // The exact element stiffness made A indefinite (compressed or inverted elements):
          // redo this step's stiffness with the PSD projection, which keeps A definite.
          sys.project_stiffness = true;
          ++sys.projected_steps;
          thread_local std::vector<DomainRef> domains;
          gather_domains(registry, model, *model.partition, domains);
          evaluate_domain_elasticity(model, domains, true, true, registry.key<DomainForces>(), sys.prediction);
          evaluate_coupling(model, domains, true, true, sys, sys.prediction, true);
          assemble_force_and_stiffness(model, domains, forces, g, true, sys);
          assemble_step_start(model, domains, fem.damping, ctx.h, sys);
          solved = solve_step(model, sys, message);
        }
        couple();
        if (!solved) {
          status.set(StepFlag::FactorizationFailed);
          status.message = "unified_solve: body '" + body.name + "': " + message;
        }
        return status;
      },
      !any_contact);
}

}  // namespace quilt
