#include "systems/step/cubature_evaluation.hpp"
#include "quilt/engine/util/parallel.hpp"
#include "systems/step/domain_elasticity.hpp"

#include <algorithm>
#include <atomic>

#include "quilt/engine/math/symmetrize.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"
#include "systems/step/fixed_modes.hpp"

namespace quilt {

namespace {

// (∂vec(F)/∂q)ᵀ of every rule element, r × 9 each (stored transposed so the products below
// run down contiguous r-long columns): dF_sc/dx_{k,s} = B(k, c), so column s + 3c is
// Σ_k B(k, c) (row s of U_k)ᵀ. Once per rule and basis. The domain's r may be below R (rows
// r..RP stay zero, so the kernel's extra rows and columns are zero).
template <int R>
void build_rule_dfdq(const FemAssembly& fem, const DomainRef& d, const ElementRule& rule, DomainForces& out) {
  constexpr int RP = padded_modes(R);  // rows R..RP stay zero
  const int r = d.r;
  out.rule_dfdq.setZero(static_cast<Eigen::Index>(9 * RP * rule.elements.size()));
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const auto& tet = fem.tets[e];
    const Mat3& Dm_inv = fem.rest[e].Dm_inv;
    Eigen::Matrix<double, 4, 3> B;
    B.bottomRows<3>() = Dm_inv;
    B.row(0) = -Dm_inv.colwise().sum();
    Eigen::Map<Eigen::Matrix<double, RP, 9>> Dt(out.rule_dfdq.data() + 9 * RP * static_cast<Eigen::Index>(j));
    for (int k = 0; k < 4; ++k) {
      const auto Uk = d.rows->middleRows<3>(3 * static_cast<Eigen::Index>(tet[k]));
      for (int c = 0; c < 3; ++c)
        for (int sd = 0; sd < 3; ++sd) Dt.col(sd + 3 * c).head(r) += B(k, c) * Uk.row(sd).transpose();
    }
  }
}

// With D = ∂vec(F)/∂q stored per element (build_rule_dfdq), Uᵀ K_e U = W Dᵀ (∂P/∂F) D and
// Uᵀ f_e = −W Dᵀ vec(P): the 9 × 9 material tangent is projected directly, never the 12 × 12
// element stiffness. 81r + 9r² multiply-adds per element (5.2k at r = 20) instead of
// DESIGN §5's 144r + 12r² after forming K_e (8.4k with it); the same values to round-off.
// A domain of r < R modes (a per-domain or budget count between the compiled ones) runs at R
// with zero rows: on the hammock as one domain at 12 modes, the stage took 0.023 ms in the
// dynamic-size kernel and 0.010 padded to 15 (16 rows).
template <int R>
void domain_rule_fixed(const FemAssembly& fem, const DomainRef& d, const ElementRule& rule, bool stiffness,
                       unsigned flags, DomainForces& out) {
  constexpr int RP = padded_modes(R);
  if (out.rule_dfdq_for[0] != &rule || out.rule_dfdq_for[1] != d.rows->data() || out.rule_dfdq_modes != d.r ||
      out.rule_dfdq.size() != static_cast<Eigen::Index>(9 * RP * rule.elements.size())) {
    build_rule_dfdq<R>(fem, d, rule, out);
    out.rule_dfdq_for[0] = &rule;
    out.rule_dfdq_for[1] = d.rows->data();
    out.rule_dfdq_modes = d.r;
  }
  Eigen::Matrix<double, RP, 1> internal = Eigen::Matrix<double, RP, 1>::Zero();
  Eigen::Matrix<double, RP, RP> K = Eigen::Matrix<double, RP, RP>::Zero();
  Eigen::Matrix<double, RP, 9> T;
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const double w = rule.weights[static_cast<Eigen::Index>(j)];
    const auto& tet = fem.tets[e];
    Vec12 xe;
    for (int a = 0; a < 4; ++a) xe.segment<3>(3 * a) = out.local_positions.segment<3>(3 * tet[a]);
    const TetRest& rest = fem.rest[e];
    const StressResult st = compute_stress(fem.material, compute_deformation_gradient(rest, xe), flags);
    const double wW = w * rest.volume;
    out.energy += wW * st.psi;
    out.clamped_elements += st.clamped ? 1 : 0;
    const Eigen::Map<const Eigen::Matrix<double, RP, 9>> Dt(out.rule_dfdq.data() + 9 * RP * static_cast<Eigen::Index>(j));
    const Vec9 P = wW * Eigen::Map<const Vec9>(st.P.data());
    internal.noalias() -= Dt.lazyProduct(P);
    if (stiffness) {
      // lazyProduct: Eigen sends even fixed-size products this large (rows + cols + depth ≥ 20)
      // to its blocked GEMM, whose packing costs more than the arithmetic here. The weight
      // goes on the 81 entries of ∂P/∂F once, not into every product term.
      const Mat9 C = wW * st.dPdF;
      T.noalias() = Dt.lazyProduct(C);
      K.noalias() += T.lazyProduct(Dt.transpose());
    }
  }
  out.internal = internal.head(d.r);
  if (stiffness) out.stiffness = K.topLeftCorner(d.r, d.r);
}

// The exact linear part (ElementRule::linear_correction): the rule's Σ w U_eᵀK_e(rest)U_e q is
// swapped for K₀q. Coefficient-wise products: r × r, no GEMM packing or threads per call.
void add_linear_correction(const ElementRule& rule, const DomainRef& d, bool stiffness, DomainForces& out) {
  if (rule.linear_correction.size() == 0) return;
  const MatX& dK = rule.linear_correction;
  const VecX& q = d.reduced->q;
  for (int j = 0; j < d.r; ++j) {
    const double dq = dK.col(j).dot(q);  // ΔK symmetric: row j · q
    out.internal[j] -= dq;
    out.energy += 0.5 * q[j] * dq;
  }
  if (stiffness) out.stiffness += dK;
}

}  // namespace

void evaluate_domain_rule(const SubspaceModel& model, int domain, const DomainRef& d, const ElementRule& rule,
                          bool stiffness, bool project, WriteKey<DomainForces> key) {
  DomainForces& out = d.forces_for(key);
  const FemAssembly& fem = *model.domain_assembly[domain];
  const unsigned flags = kEnergy | kForce | (stiffness ? kStiffness | (project ? kProjectPsd : 0u) : 0u);
  out.internal.setZero(d.r);
  if (stiffness) out.stiffness.setZero(d.r, d.r);
  out.energy = 0.0;
  out.clamped_elements = out.inverted_elements = 0;
  if (d.rows && with_fixed_modes(fixed_modes_ceiling(d.r), [&](auto R) { domain_rule_fixed<decltype(R)::value>(fem, d, rule, stiffness, flags, out); })) {
    if (stiffness) symmetrize(out.stiffness);
    add_linear_correction(rule, d, stiffness, out);
    return;
  }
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
      if (d.rows)
        Ue.middleRows<3>(3 * a) = d.rows->middleRows<3>(3 * tet[a]);
      else
        Ue.middleRows<3>(3 * a) = d.basis->U.middleRows<3>(3 * tet[a]);
    }
    const ElementResult r = compute_element(fem.material, fem.rest[e], xe, flags);
    out.energy += w * r.energy;
    out.clamped_elements += r.clamped ? 1 : 0;
    out.internal.noalias() += w * (Ue.transpose() * r.force);
    if (stiffness) {
      // Coefficient-based products: at 12 × r Eigen's blocked GEMM spends more on packing
      // than on the arithmetic (and the weight goes on K, 144 values, not on the r × r result).
      KU.noalias() = (w * r.stiffness).lazyProduct(Ue);
      out.stiffness.noalias() += Ue.transpose().lazyProduct(KU);
    }
  }
  if (stiffness) symmetrize(out.stiffness);
  add_linear_correction(rule, d, stiffness, out);
}

void fill_group_kinematics(const CouplingGroup& grp, const std::vector<DomainRef>& domains, CouplingTerms& c,
                           const std::vector<int>* vertices) {
  const int n = vertices ? static_cast<int>(vertices->size()) : grp.assembly->vertex_count;
  // Sized on first use (the rows of vertices never listed stay zero, as nothing reads them).
  if (c.G.rows() != 3 * grp.assembly->vertex_count || c.G.cols() != grp.dimension)
    c.G.setZero(3 * grp.assembly->vertex_count, grp.dimension);
  for (int j = 0; j < n; ++j) {
    const int i = vertices ? (*vertices)[j] : j;
    const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
    const DomainRef& d = domains[grp.owners[slot]];
    const Vec3 xl = d.forces->local_positions.segment<3>(3 * k);
    c.positions.segment<3>(3 * i) = d.frame->c + d.frame->R * xl;
    velocity_map(d, k, xl, c.G.block(3 * i, grp.owner_offset[slot], 3, d.nq));
  }
}

namespace {

// Averages the diagonal owner blocks (filled whole) with their transposes, mirrors the upper
// off-diagonal ones unless the kernel keeps them upper only (CouplingTerms::upper), and adds the
// full tangent's geometric terms from the rule vertices' forces.
void finish_group_stiffness(const CouplingGroup& grp, const std::vector<DomainRef>& domains, bool stiffness,
                            bool geometric, CouplingTerms& c) {
  if (stiffness) {
    const int owners = static_cast<int>(grp.owners.size());
    for (int s = 0; s < owners; ++s) {
      const int off_s = grp.owner_offset[s], nq_s = domains[grp.owners[s]].nq;
      for (int i = 0; i < nq_s; ++i)
        for (int k = i + 1; k < nq_s; ++k) {
          double& upper = c.stiffness(off_s + i, off_s + k);
          double& lower = c.stiffness(off_s + k, off_s + i);
          upper = lower = 0.5 * (upper + lower);
        }
      if (c.upper) continue;
      for (int t = s + 1; t < owners; ++t) {
        const int off_t = grp.owner_offset[t], nq_t = domains[grp.owners[t]].nq;
        c.stiffness.block(off_t, off_s, nq_t, nq_s) = c.stiffness.block(off_s, off_t, nq_s, nq_t).transpose();
      }
    }
  }
  if (geometric) {
    for (int v : c.rule_vertices) {
      const int slot = grp.vertex_slot[v], k = grp.vertex_local[v];
      const DomainRef& d = domains[grp.owners[slot]];
      const int o = grp.owner_offset[slot];
      add_geometric_stiffness(d, k, d.forces->local_positions.segment<3>(3 * k), c.vertex_force.segment<3>(3 * v),
                              c.geometric.block(o, o, d.nq, d.nq));
    }
  }
}

// The vertex pairs of a uniform rule (CouplingTerms::pair_rows ...): every (a, b) of a rule
// element with b's owner slot at or after a's, rows by (owner slot, vertex), columns by (owner
// slot, vertex). Once per rule. armadillo_101k's 11 × 20 rules (1,414 coupling elements) give
// 4,521 (row vertex, column owner) projections where per-element projection made 9,374;
// octopus_softcon_83k's (2,352) 4,115 against 14,946.
void build_rule_pairs(const CouplingGroup& grp, const ElementRule& rule, CouplingTerms& c) {
  const FemAssembly& fem = *grp.assembly;
  const int owners = static_cast<int>(grp.owners.size());
  auto key = [&](int v) { return std::pair<int, int>(grp.vertex_slot[v], v); };
  std::vector<std::pair<std::pair<int, int>, std::pair<int, int>>> pairs;  // (row key, column key)
  pairs.reserve(16 * rule.elements.size());
  for (int e : rule.elements)
    for (int a : fem.tets[e])
      for (int b : fem.tets[e])
        if (grp.vertex_slot[b] >= grp.vertex_slot[a]) pairs.push_back({key(a), key(b)});
  std::sort(pairs.begin(), pairs.end());
  pairs.erase(std::unique(pairs.begin(), pairs.end()), pairs.end());
  c.pair_rows.clear();
  c.pair_col.resize(pairs.size());
  c.pair_begin.clear();
  for (std::size_t p = 0; p < pairs.size(); ++p) {
    const int v = pairs[p].first.second;
    if (c.pair_rows.empty() || c.pair_rows.back() != v) {
      c.pair_rows.push_back(v);
      c.pair_begin.resize(c.pair_rows.size() * (owners + 1), static_cast<int>(p));
    }
    c.pair_col[p] = pairs[p].second.second;
    // Column slots up to and including this pair's end here: later pairs of the row move them on.
    const std::size_t row = c.pair_rows.size() - 1;
    for (int t = pairs[p].second.first + 1; t <= owners; ++t) c.pair_begin[row * (owners + 1) + t] = static_cast<int>(p + 1);
  }
  c.element_pairs.assign(16 * rule.elements.size(), -1);
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const auto& tet = fem.tets[rule.elements[j]];
    for (int a = 0; a < 4; ++a)
      for (int b = 0; b < 4; ++b) {
        if (grp.vertex_slot[tet[b]] < grp.vertex_slot[tet[a]]) continue;
        const auto it = std::lower_bound(pairs.begin(), pairs.end(), std::make_pair(key(tet[a]), key(tet[b])));
        c.element_pairs[16 * j + 4 * a + b] = static_cast<int>(it - pairs.begin());
      }
  }
  c.pair_stiffness.setZero(static_cast<Eigen::Index>(9 * pairs.size()));
  c.pair_slot_rows.assign(static_cast<std::size_t>(owners + 1), 0);
  c.pair_counts.assign(static_cast<std::size_t>(owners * owners), 0);
  for (std::size_t i = 0; i < c.pair_rows.size(); ++i) {
    const int s = grp.vertex_slot[c.pair_rows[i]];
    c.pair_slot_rows[static_cast<std::size_t>(s) + 1] = static_cast<int>(i) + 1;
    for (int t = s; t < owners; ++t)
      c.pair_counts[static_cast<std::size_t>(owners * s + t)] +=
          c.pair_begin[i * (owners + 1) + t + 1] - c.pair_begin[i * (owners + 1) + t];
  }
  for (int s = 0; s < owners; ++s)  // slots without rows start where the one before ends
    c.pair_slot_rows[static_cast<std::size_t>(s) + 1] =
        std::max(c.pair_slot_rows[static_cast<std::size_t>(s) + 1], c.pair_slot_rows[static_cast<std::size_t>(s)]);
  static std::atomic<std::uint64_t> next_id{1};  // (groups build their pairs in parallel)
  c.pairs_id = next_id.fetch_add(1, std::memory_order_relaxed);
}

// Each rule element's weighted stiffness into its vertex pairs (pair_stiffness zeroed first).
void add_pair_stiffness(const CouplingTerms& c, std::size_t j, double w, const Mat12& K, VecX& pair_stiffness) {
  for (int a = 0; a < 4; ++a)
    for (int b = 0; b < 4; ++b) {
      const int p = c.element_pairs[16 * j + 4 * a + b];
      if (p >= 0) Eigen::Map<Mat3>(pair_stiffness.data() + 9 * p) += w * K.block<3, 3>(3 * a, 3 * b);
    }
}

// One owner-pair block (s, t) of a uniform rule's Gᵀ K G at a fixed r, in fixed-size pieces.
// Everything with r rows is kept r × 3 or r × r column-major (the q-rows of K G_e transposed,
// the rigid-rows-by-q-columns blocks transposed), so every product runs down contiguous r-long
// columns; padded to RP rows (zeros below r) where r is not a multiple of the vector width
// (padded_modes), and only the leading r rows written out.
template <int R>
struct PairBlock {
  static constexpr int RP = padded_modes(R);
  using MatR3 = Eigen::Matrix<double, RP, 3>;
  using MatRR = Eigen::Matrix<double, RP, RP>;
  MatRR qq;
  MatR3 qv, qw;      // q rows × v, ω columns
  MatR3 vq_t, wq_t;  // (v, ω rows × q columns)ᵀ
  Mat3 vv, vw, wv, ww;
  void clear() {
    qq.setZero(), qv.setZero(), qw.setZero(), vq_t.setZero(), wq_t.setZero();
    vv.setZero(), vw.setZero(), wv.setZero(), ww.setZero();
  }
};

bool free_slot(const CouplingGroup& grp, const std::vector<DomainRef>& domains, int slot) {
  const DomainRef& d = domains[grp.owners[slot]];
  return d.nq > d.r;
}

// The rule's elements at a fixed r: energy, forces (through (R U)ᵀ and the rigid rows), the
// rule vertices' forces for the full tangent, and the weighted stiffness per vertex pair.
template <int R>
void uniform_group_elements_fixed(const CouplingGroup& grp, const std::vector<DomainRef>& domains,
                                  const ElementRule& rule, unsigned flags, bool geometric, CouplingTerms& c) {
  using MatR3 = typename PairBlock<R>::MatR3;
  constexpr int kMaxOwners = 4;  // a tet touches at most four domains
  bool free_owner[kMaxOwners];
  for (int s = 0; s < static_cast<int>(grp.owners.size()); ++s) free_owner[s] = free_slot(grp, domains, s);
  const FemAssembly& fem = *grp.assembly;
  const bool stiffness = (flags & kStiffness) != 0;
  if (stiffness) c.pair_stiffness.setZero();
  // (R U)ᵀ of the rule's vertices, laid out RP × 3 (rows R..RP zero) by evaluate_uniform_group_rule.
  auto rt = [&](int v) { return Eigen::Map<const MatR3>(c.rule_ru.data() + c.rule_ru_offset[v]); };
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const double w_e = rule.weights[static_cast<Eigen::Index>(j)];
    const auto& tet = fem.tets[e];
    Vec12 xe;
    for (int a = 0; a < 4; ++a) xe.segment<3>(3 * a) = c.positions.segment<3>(3 * tet[a]);
    const ElementResult res = compute_element(fem.material, fem.rest[e], xe, flags);
    c.energy += w_e * res.energy;
    c.clamped_elements += res.clamped ? 1 : 0;
    for (int a = 0; a < 4; ++a) {
      const int v = tet[a], slot = grp.vertex_slot[v], off = grp.owner_offset[slot];
      const Vec3 fa = w_e * res.force.segment<3>(3 * a);
      c.force.segment<R>(off).noalias() += rt(v).template topRows<R>().lazyProduct(fa);
      if (free_owner[slot]) {
        c.force.segment<3>(off + R) += fa;
        c.force.segment<3>(off + R + 3) += c.lever.col(v).cross(fa);
      }
      if (geometric) c.vertex_force.segment<3>(3 * v) += fa;
    }
    if (stiffness) add_pair_stiffness(c, j, w_e, res.stiffness, c.pair_stiffness);
  }
}

// Adds owner block (su, tw) of the group's Gᵀ K G (tw ≥ su) into B from the pair sums: each row
// vertex a of owner su once, its rows of K G_e over tw's vertices, then G_aᵀ(K G_e). Up to four
// row vertices are stacked so the q × q block takes one rank-12 update (n_rows · 3 r²
// multiply-adds in all) instead of four rank-3 ones.
// qq += A Bᵀ (A, B: RP × 12, their first K columns) on and above qq's diagonal only, in
// 4-column strips each down to its last row: at RP = 20, 60% of the whole product.
template <int RP, int K, int C0 = 0, class MatRR, class Mat>
void add_upper_product(MatRR& qq, const Mat& A, const Mat& B) {
  if constexpr (C0 < RP) {
    constexpr int W = RP - C0 < 4 ? RP - C0 : 4;
    qq.template block<C0 + W, W>(0, C0).noalias() +=
        A.template block<C0 + W, K>(0, 0).lazyProduct(B.template block<W, K>(C0, 0).transpose());
    add_upper_product<RP, K, C0 + W>(qq, A, B);
  }
}

// With `upper_only` (a diagonal block, su == tw, whose caller mirrors it), the q × q part is
// formed on and above its diagonal only; the rest of B whole.
template <int R>
void project_pair_block(const CouplingGroup& grp, const std::vector<DomainRef>& domains, const CouplingTerms& c,
                        int su, int tw, PairBlock<R>& B, bool upper_only = false) {
  constexpr int RP = PairBlock<R>::RP;
  using MatR3 = typename PairBlock<R>::MatR3;
  const bool free_u = free_slot(grp, domains, su), free_w = free_slot(grp, domains, tw);
  auto rt = [&](int v) { return Eigen::Map<const MatR3>(c.rule_ru.data() + c.rule_ru_offset[v]); };
  // Up to four row vertices of one owner stacked: r × 12 (rows R..RP stay zero).
  using Stack = Eigen::Matrix<double, RP, 12>;
  Stack RTs = Stack::Zero(), KGs = RTs;
  auto flush = [&](int m) {
    if (upper_only) {
      switch (m) {
        case 1: add_upper_product<RP, 3>(B.qq, RTs, KGs); break;
        case 2: add_upper_product<RP, 6>(B.qq, RTs, KGs); break;
        case 3: add_upper_product<RP, 9>(B.qq, RTs, KGs); break;
        case 4: add_upper_product<RP, 12>(B.qq, RTs, KGs); break;
        default: break;
      }
      return;
    }
    switch (m) {  // not GEMM (see domain_rule_fixed)
      case 1: B.qq.noalias() += RTs.template leftCols<3>().lazyProduct(KGs.template leftCols<3>().transpose()); break;
      case 2: B.qq.noalias() += RTs.template leftCols<6>().lazyProduct(KGs.template leftCols<6>().transpose()); break;
      case 3: B.qq.noalias() += RTs.template leftCols<9>().lazyProduct(KGs.template leftCols<9>().transpose()); break;
      case 4: B.qq.noalias() += RTs.lazyProduct(KGs.transpose()); break;
      default: break;
    }
  };
  const int* begin = c.pair_begin.data();
  const int stride = static_cast<int>(grp.owners.size()) + 1;
  int m = 0;
  for (int i = c.pair_slot_rows[static_cast<std::size_t>(su)]; i < c.pair_slot_rows[static_cast<std::size_t>(su) + 1]; ++i) {
    const int p0 = begin[i * stride + tw], p1 = begin[i * stride + tw + 1];
    if (p0 == p1) continue;
    const int va = c.pair_rows[static_cast<std::size_t>(i)];
    auto KGq = KGs.template middleCols<3>(3 * m);  // (rows of K G_e for a, q columns of tw)ᵀ
    KGq.setZero();
    Mat3 KGv = Mat3::Zero(), KGw = Mat3::Zero();
    for (int p = p0; p < p1; ++p) {
      const int vb = c.pair_col[p];
      const Eigen::Map<const Mat3> Kab(c.pair_stiffness.data() + 9 * p);
      KGq.noalias() += rt(vb).lazyProduct(Kab.transpose());
      if (free_w) {
        KGv += Kab;
        KGw.noalias() -= Kab * skew(c.lever.col(vb));
      }
    }
    const auto RTa = rt(va);
    RTs.template middleCols<3>(3 * m) = RTa;
    const Mat3 La = skew(c.lever.col(va));
    if (free_w) {
      B.qv.noalias() += RTa.lazyProduct(KGv);
      B.qw.noalias() += RTa.lazyProduct(KGw);
    }
    if (free_u) {
      B.vq_t += KGq;
      B.wq_t.noalias() += KGq.lazyProduct(La.transpose());
      if (free_w) {
        B.vv += KGv;
        B.vw += KGw;
        B.wv.noalias() += La * KGv;
        B.ww.noalias() += La * KGw;
      }
    }
    if (++m == 4) flush(4), m = 0;
  }
  flush(m);
}

// B's leading R rows into dst (nq_s × nq_t), assigned or added.
template <int R, class Dst>
void put_pair_block(const PairBlock<R>& B, bool free_s, bool free_t, bool add, Dst&& dst) {
  auto put = [&](int r0, int c0, const auto& m) {
    auto d = dst.block(r0, c0, m.rows(), m.cols());
    if (add) d += m;
    else d = m;
  };
  put(0, 0, B.qq.template topLeftCorner<R, R>());
  if (free_t) put(0, R, B.qv.template topRows<R>()), put(0, R + 3, B.qw.template topRows<R>());
  if (free_s) {
    put(R, 0, B.vq_t.template topRows<R>().transpose()), put(R + 3, 0, B.wq_t.template topRows<R>().transpose());
    if (free_t) put(R, R, B.vv), put(R, R + 3, B.vw), put(R + 3, R, B.wv), put(R + 3, R + 3, B.ww);
  }
}

// The uniform rule at a fixed r shared by every owner: the same sums as the dynamic version,
// per owner-pair block in fixed-size scratch, written into c.stiffness once per group (the upper
// blocks only, CouplingTerms::upper: mirroring them here cost a strided transpose per block, and
// the assembly read the group's whole dim × dim back from the other core's cache). A deferred
// group (CouplingTerms::deferred) stops after the elements: the assembly projects its pairs.
template <int R>
void uniform_group_stiffness_fixed(const CouplingGroup& grp, const std::vector<DomainRef>& domains,
                                   const ElementRule& rule, unsigned flags, bool geometric, CouplingTerms& c) {
  uniform_group_elements_fixed<R>(grp, domains, rule, flags, geometric, c);
  if (c.deferred) return;
  thread_local PairBlock<R> B;  // per thread, not on the stack: ~17 KB at r = 40
  const int owners = static_cast<int>(grp.owners.size());
  for (int s = 0; s < owners; ++s)
    for (int t = s; t < owners; ++t) {
      B.clear();
      project_pair_block<R>(grp, domains, c, s, t, B);
      const DomainRef &ds = domains[grp.owners[s]], &dt = domains[grp.owners[t]];
      put_pair_block<R>(B, ds.nq > ds.r, dt.nq > dt.r, false,
                        c.stiffness.block(grp.owner_offset[s], grp.owner_offset[t], ds.nq, dt.nq));
    }
}

// Vertex v's (R U)ᵀ in c.rule_ru: r × 3, its columns padded_modes(r) apart (the rows between
// stay zero), so the fixed-size kernels read it as padded columns without a copy.
using RuMap = Eigen::Map<const MatX, 0, Eigen::OuterStride<>>;
RuMap ru_of(const CouplingTerms& c, int v, int r) {
  return RuMap(c.rule_ru.data() + c.rule_ru_offset[v], r, 3, Eigen::OuterStride<>(padded_modes(r)));
}

// Uniform weights: G_e is never formed. Vertex a of owner o has the row block
// G_a = [R_o U_a | I | −[ℓ_a]×] over o's columns only (ℓ_a = R_o x̃_a, none of the rigid part for
// an anchored owner). With one weight per element, Σ_e w_e G_eᵀK_eG_e = Σ_(a,b) G_aᵀ(Σ_e w_e K_e,ab)G_b:
// the rule's element stiffness is summed per vertex pair first (add_pair_stiffness), then each
// row vertex a takes K G's rows from its pairs and G_aᵀ(K G) once per column owner at or after
// its own (the upper blocks; the lower ones are mirrored once per step). The rule's elements
// share vertices, so this is 4,521 row-vertex × column-owner projections on armadillo_101k's
// 11 × 20 rules against 9,374 per element (coupling 1.03 → 0.76 ms/step, -march=native).
void evaluate_uniform_group_rule(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                                 const ElementRule& rule, bool stiffness, bool project, CouplingTerms& c) {
  const CouplingGroup& grp = model.groups[c.group];
  const FemAssembly& fem = *grp.assembly;
  const int dim = grp.dimension;
  const int n = fem.vertex_count;
  if (c.rule_ru_offset.size() != static_cast<std::size_t>(n)) {
    // Laid out once per rule (the first step): no allocation after.
    c.rule_ru_offset.assign(n, -1);
    int cols = 0;
    for (int v : c.rule_vertices) {
      c.rule_ru_offset[v] = cols;
      cols += 3 * padded_modes(domains[grp.owners[grp.vertex_slot[v]]].r);
    }
    c.rule_ru.setZero(cols);
    c.lever.setZero(3, n);
  }
  for (int v : c.rule_vertices) {
    const int slot = grp.vertex_slot[v], k = grp.vertex_local[v];
    const DomainRef& d = domains[grp.owners[slot]];
    const Vec3 lever = d.frame->R * d.forces->local_positions.segment<3>(3 * k);
    c.positions.segment<3>(3 * v) = d.frame->c + lever;
    c.lever.col(v) = lever;
    double* rt_data = c.rule_ru.data() + c.rule_ru_offset[v];
    const bool fixed = d.rows && with_fixed_modes(d.r, [&](auto R) {
      constexpr int r = decltype(R)::value;
      using Rows = Eigen::Matrix<double, 3, r, Eigen::RowMajor>;
      Eigen::Map<Eigen::Matrix<double, r, 3>, 0, Eigen::OuterStride<padded_modes(r)>>(rt_data).noalias() =
          Eigen::Map<const Rows>(d.rows->data() + 3 * static_cast<Eigen::Index>(k) * r).transpose() * d.frame->R.transpose();
    });
    if (!fixed) {
      Eigen::Map<MatX, 0, Eigen::OuterStride<>> rt(rt_data, d.r, 3, Eigen::OuterStride<>(padded_modes(d.r)));
      if (d.rows)
        rt.noalias() = d.rows->middleRows<3>(3 * k).transpose().lazyProduct(d.frame->R.transpose());
      else
        rt.noalias() = d.basis->U.middleRows<3>(3 * k).transpose().lazyProduct(d.frame->R.transpose());
    }
  }
  const unsigned flags = kEnergy | kForce | (stiffness ? kStiffness | (project ? kProjectPsd : 0u) : 0u);
  const bool geometric = stiffness && model.full_tangent;
  if (geometric)
    for (int v : c.rule_vertices) c.vertex_force.segment<3>(3 * v).setZero();
  if (stiffness) {
    const int r0 = domains[grp.owners[0]].r;
    if (uniform_group_fixed(grp, domains) && with_fixed_modes(r0, [&](auto R) {
          uniform_group_stiffness_fixed<decltype(R)::value>(grp, domains, rule, flags, geometric, c);
        })) {
      c.upper = true;
      finish_group_stiffness(grp, domains, !c.deferred, geometric, c);
      return;
    }
  }
  thread_local Eigen::Matrix<double, 3, Eigen::Dynamic> KG_buffer;  // one vertex's rows of K G_e
  if (KG_buffer.cols() < dim) KG_buffer.resize(3, dim);
  if (stiffness) c.pair_stiffness.setZero();
  auto KGa = KG_buffer.leftCols(dim);
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const double w = rule.weights[static_cast<Eigen::Index>(j)];
    const auto& tet = fem.tets[e];
    Vec12 xe;
    for (int a = 0; a < 4; ++a) xe.segment<3>(3 * a) = c.positions.segment<3>(3 * tet[a]);
    const ElementResult res = compute_element(fem.material, fem.rest[e], xe, flags);
    c.energy += w * res.energy;
    c.clamped_elements += res.clamped ? 1 : 0;
    for (int a = 0; a < 4; ++a) {
      const int v = tet[a], slot = grp.vertex_slot[v], off = grp.owner_offset[slot];
      const DomainRef& d = domains[grp.owners[slot]];
      const Vec3 fa = w * res.force.segment<3>(3 * a);
      c.force.segment(off, d.r).noalias() += ru_of(c, v, d.r) * fa;
      if (d.nq > d.r) {
        c.force.segment<3>(off + d.r) += fa;
        c.force.segment<3>(off + d.r + 3) += c.lever.col(v).cross(fa);
      }
      if (geometric) c.vertex_force.segment<3>(3 * v) += fa;
    }
    if (stiffness) add_pair_stiffness(c, j, w, res.stiffness, c.pair_stiffness);
  }
  if (stiffness) {
    const int owners = static_cast<int>(grp.owners.size());
    for (std::size_t i = 0; i < c.pair_rows.size(); ++i) {
      const int va = c.pair_rows[i], slot_a = grp.vertex_slot[va], off_a = grp.owner_offset[slot_a];
      const DomainRef& da = domains[grp.owners[slot_a]];
      // Rows of K G_e for vertex a, in the columns of owners at or after a's.
      KGa.rightCols(dim - off_a).setZero();
      for (int t = slot_a; t < owners; ++t) {
        const DomainRef& db = domains[grp.owners[t]];
        const int off_b = grp.owner_offset[t];
        for (int p = c.pair_begin[i * (owners + 1) + t]; p < c.pair_begin[i * (owners + 1) + t + 1]; ++p) {
          const int vb = c.pair_col[p];
          const Eigen::Map<const Mat3> Kab(c.pair_stiffness.data() + 9 * p);
          KGa.middleCols(off_b, db.r).noalias() += Kab.lazyProduct(ru_of(c, vb, db.r).transpose());
          if (db.nq > db.r) {
            KGa.middleCols<3>(off_b + db.r) += Kab;
            KGa.middleCols<3>(off_b + db.r + 3) -= Kab * skew(c.lever.col(vb));
          }
        }
      }
      // G_aᵀ (K G_e): its r rows (R U_a)ᵀ, then I and [ℓ_a]× for a free owner.
      const int cols = dim - off_a;
      auto H = c.stiffness.block(off_a, off_a, da.nq, cols);
      H.topRows(da.r).noalias() += ru_of(c, va, da.r).lazyProduct(KGa.rightCols(cols));
      if (da.nq > da.r) {
        H.middleRows<3>(da.r) += KGa.rightCols(cols);
        H.middleRows<3>(da.r + 3).noalias() += skew(c.lever.col(va)).lazyProduct(KGa.rightCols(cols));
      }
    }
  }
  if (stiffness) c.upper = true;
  finish_group_stiffness(grp, domains, stiffness, geometric, c);
}

}  // namespace

bool uniform_group_fixed(const CouplingGroup& grp, const std::vector<DomainRef>& domains) {
  if (grp.owners.empty() || grp.owners.size() > 4) return false;
  const int r0 = domains[grp.owners[0]].r;
  for (int o : grp.owners)
    if (domains[o].r != r0) return false;
  return with_fixed_modes(r0, [](auto) {});
}

namespace {

// UnifiedSystem::deferred_blocks ... deferred_key for the groups' current deferral.
void make_deferred_plan(const SubspaceModel& model, UnifiedSystem& sys) {
  auto& blocks = sys.deferred_blocks;
  auto& begin = sys.deferred_begin;
  auto& sources = sys.deferred_sources;
  blocks.clear(), begin.clear(), sources.clear();
  sys.deferred_key.assign(sys.coupling.size(), 0);
  for (std::size_t g = 0; g < sys.coupling.size(); ++g) {
    const CouplingTerms& c = sys.coupling[g];
    if (!c.deferred) continue;
    sys.deferred_key[g] = c.pairs_id;
    const CouplingGroup& grp = model.groups[c.group];
    for (std::size_t a = 0; a < grp.owners.size(); ++a)
      for (std::size_t b = a; b < grp.owners.size(); ++b) blocks.emplace_back(grp.owners[a], grp.owners[b]);
  }
  std::sort(blocks.begin(), blocks.end());
  blocks.erase(std::unique(blocks.begin(), blocks.end()), blocks.end());
  begin.assign(blocks.size() + 1, 0);
  auto block_of = [&](int i, int j) {
    return static_cast<std::size_t>(std::lower_bound(blocks.begin(), blocks.end(), std::make_pair(i, j)) - blocks.begin());
  };
  std::vector<int> cost(blocks.size(), 0);
  for (int pass = 0; pass < 2; ++pass) {  // counted, then placed in group order
    for (const CouplingTerms& c : sys.coupling) {
      if (!c.deferred) continue;
      const CouplingGroup& grp = model.groups[c.group];
      const int owners = static_cast<int>(grp.owners.size());
      for (int a = 0; a < owners; ++a)
        for (int b = a; b < owners; ++b) {
          const std::size_t k = block_of(grp.owners[a], grp.owners[b]);
          if (pass == 0) {
            ++begin[k + 1];
            cost[k] += c.pair_counts[static_cast<std::size_t>(owners * a + b)];
          } else {
            sources[static_cast<std::size_t>(begin[k]++)] = {static_cast<int>(&c - sys.coupling.data()), a, b};
          }
        }
    }
    if (pass == 0) {
      for (std::size_t k = 0; k < blocks.size(); ++k) begin[k + 1] += begin[k];
      sources.resize(static_cast<std::size_t>(begin.back()));
    } else {
      for (std::size_t k = blocks.size(); k > 0; --k) begin[k] = begin[k - 1];
      begin[0] = 0;
    }
  }
  // Largest first (the diagonal blocks gather every group of their domain), so the last tasks
  // taken are short ones.
  sys.deferred_pairs = 0;
  for (int n : cost) sys.deferred_pairs += static_cast<std::size_t>(n);
  sys.deferred_order.resize(blocks.size());
  for (std::size_t k = 0; k < blocks.size(); ++k) sys.deferred_order[k] = static_cast<int>(k);
  std::sort(sys.deferred_order.begin(), sys.deferred_order.end(),
            [&](int a, int b) { return cost[a] != cost[b] ? cost[a] > cost[b] : a < b; });
}

}  // namespace

void project_deferred_coupling(const SubspaceModel& model, const std::vector<DomainRef>& domains, bool lower,
                               UnifiedSystem& sys) {
  auto& blocks = sys.deferred_blocks;
  auto& begin = sys.deferred_begin;
  auto& sources = sys.deferred_sources;
  auto& order = sys.deferred_order;
  // The plan depends only on which groups defer with which pair lists (the groups change with a
  // cut, their rules with a level): kept while the key stays.
  bool same = sys.deferred_key.size() == sys.coupling.size();
  for (std::size_t g = 0; g < sys.coupling.size(); ++g) {
    const std::uint64_t id = sys.coupling[g].deferred ? sys.coupling[g].pairs_id : 0;
    same = same && sys.deferred_key[g] == id;
  }
  if (!same) make_deferred_plan(model, sys);
  if (blocks.empty()) return;
  // Each block by one task, its sources summed into one fixed-size block in group order, then
  // added to the matrix once: the same bits whichever thread sums it, at any thread count.
  // A diagonal block is made symmetric first (below), so the matrix's symmetric part stays
  // symmetric to the bit.
  for_each_index_dynamic(static_cast<int>(blocks.size()), sys.deferred_pairs >= kParallelBodyElements, [&](int task) {
    const int k = order[static_cast<std::size_t>(task)];
    const auto [i, j] = blocks[static_cast<std::size_t>(k)];
    const DomainRef &di = domains[i], &dj = domains[j];
    with_fixed_modes(di.r, [&](auto RC) {
      constexpr int R = decltype(RC)::value;
      thread_local PairBlock<R> B;
      // Fixed size (no heap: a worker that first takes a block late in a run must not allocate).
      thread_local Eigen::Matrix<double, R + 6, R + 6> scratch;
      B.clear();
      for (int s = begin[static_cast<std::size_t>(k)]; s < begin[static_cast<std::size_t>(k) + 1]; ++s) {
        const UnifiedSystem::DeferredSource& src = sources[static_cast<std::size_t>(s)];
        const CouplingTerms& c = sys.coupling[static_cast<std::size_t>(src.group)];
        project_pair_block<R>(model.groups[c.group], domains, c, src.a, src.b, B, i == j);
      }
      auto H = scratch.topLeftCorner(di.nq, dj.nq);
      put_pair_block<R>(B, di.nq > di.r, dj.nq > dj.r, false, H);
      // A diagonal block: its q × q part was formed above the diagonal only and is mirrored;
      // the rest is averaged with its transpose (as finish_group_stiffness does per group).
      if (i == j)
        for (int a = 0; a < di.nq; ++a)
          for (int b = a + 1; b < di.nq; ++b) H(b, a) = H(a, b) = b < R ? H(a, b) : 0.5 * (H(a, b) + H(b, a));
      sys.stiffness.block(di.offset, dj.offset, di.nq, dj.nq) += H;
      if (i != j && lower) sys.stiffness.block(dj.offset, di.offset, dj.nq, di.nq) += H.transpose();
    });
  });
}

void evaluate_group_rule(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                         const ElementRule& rule, bool stiffness, bool project, CouplingTerms& c) {
  const CouplingGroup& grp = model.groups[c.group];
  const FemAssembly& fem = *grp.assembly;
  // The address alone could match a rule freed and another built in its place: the sizes too.
  if (c.rule_of_vertices != &rule ||
      (rule.component_weights.empty() && c.element_pairs.size() != 16 * rule.elements.size())) {
    // Gathered once per rule (not per step): a rule touches a few of the group's vertices.
    std::vector<char> used(grp.assembly->vertex_count, 0);
    for (int e : rule.elements)
      for (int v : fem.tets[e]) used[v] = 1;
    c.rule_vertices.clear();
    for (int v = 0; v < grp.assembly->vertex_count; ++v)
      if (used[v]) c.rule_vertices.push_back(v);
    c.rule_of_vertices = &rule;
    c.rule_ru_offset.clear();
    if (rule.component_weights.empty()) build_rule_pairs(grp, rule, c);
  }
  if (rule.component_weights.empty()) {
    evaluate_uniform_group_rule(model, domains, rule, stiffness, project, c);
    return;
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
