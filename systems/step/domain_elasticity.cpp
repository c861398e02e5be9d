#include "systems/step/domain_elasticity.hpp"

#include <algorithm>

#include "quilt/engine/error.hpp"
#include "quilt/engine/math/symmetrize.hpp"
#include "quilt/engine/util/parallel.hpp"

#include "quilt/components/fem_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "systems/step/body_parallel.hpp"
#include "systems/step/cubature_evaluation.hpp"
#include "systems/step/fixed_modes.hpp"
#include "systems/step/momentum_correction.hpp"

namespace quilt {

void init_domain_forces(const SubspaceModel& model, std::vector<DomainRef>& domains, WriteKey<DomainForces> key) {
  for (std::size_t i = 0; i < domains.size(); ++i) {
    DomainRef& d = domains[i];
    DomainForces& f = d.forces_for(key);
    const FemAssembly& fem = *model.domain_assembly[i];
    f.vertex_force.setZero(3 * fem.vertex_count);
    f.vertex_stiffness = fem.pattern;
    f.stiffness_basis.resize(0, 0);  // sized by the first exact evaluation
    f.internal.setZero(d.r);
    f.fictitious.setZero(d.r);
    f.dof_column.clear();
    f.dof_transpose.clear();
    if (!d.info->full_space) {
      f.stiffness.setZero(d.r, d.r);
      continue;
    }
    f.stiffness.resize(0, 0);
    full_space_dof_columns(d.basis->U, f.dof_column, f.dof_scale);
    f.dof_stiffness.setZero(f.vertex_stiffness.nonZeros());
    f.dof_transpose = transpose_positions(f.vertex_stiffness);
  }
}

std::vector<int> transpose_positions(const SparseMat& K) {
  // The pattern is symmetric: the transpose of (i, j) is found in column i.
  std::vector<int> t(static_cast<std::size_t>(K.nonZeros()), -1);
  for (int j = 0; j < K.outerSize(); ++j)
    for (int p = K.outerIndexPtr()[j]; p < K.outerIndexPtr()[j + 1]; ++p) {
      const int i = K.innerIndexPtr()[p];
      const int* begin = K.innerIndexPtr() + K.outerIndexPtr()[i];
      const int* end = K.innerIndexPtr() + K.outerIndexPtr()[i + 1];
      const int* at = std::lower_bound(begin, end, j);
      QUILT_ASSERT(at != end && *at == j, "transpose_positions: the pattern is not symmetric");
      t[static_cast<std::size_t>(p)] = static_cast<int>(at - K.innerIndexPtr());
    }
  return t;
}

void full_space_dof_columns(const Eigen::Ref<const MatX>& U, std::vector<int>& column, VecX& scale) {
  column.assign(static_cast<std::size_t>(U.rows()), -1);
  scale.setZero(U.rows());
  for (Eigen::Index j = 0; j < U.cols(); ++j)
    for (Eigen::Index i = 0; i < U.rows(); ++i)
      if (U(i, j) != 0.0) column[static_cast<std::size_t>(i)] = static_cast<int>(j), scale[i] = U(i, j);
}

namespace {

// Uᵀ K U of a domain evaluated exactly, from U row-major (Ur = SubspaceModel::basis_rows). K is
// read by columns: column k of K is row k of Kᵀ U, accumulated from the rows Ur(i) of k's
// neighbours, so K is streamed once and every output row is written once. Eigen's
// `K * U` streams K once per mode and `Uᵀ.lazyProduct(K U)` reads both 3n × r matrices once per
// entry of the r × r result: on armadillo_101k as one domain at 40 modes they took 70 and 25
// ms a step against the element assembly's 50, serial. The r × r sum runs over fixed row ranges
// (their partial sums added in range order: the same bits at any thread count), each in
// 64-row blocks that stay in L1. The result is the transpose of Uᵀ K U up to round-off, which
// symmetrize() makes the same.
constexpr int kStiffnessChunks = 32;
constexpr int kStiffnessBlock = 64;

void project_exact_stiffness(const SparseMat& K, const RowMatX& Ur, DomainForces& out) {
  const int n = static_cast<int>(K.outerSize());
  const int r = static_cast<int>(Ur.cols());
  if (out.stiffness_basis.rows() != n || out.stiffness_basis.cols() != r) out.stiffness_basis.resize(n, r);
  if (out.stiffness_partials.rows() != r || out.stiffness_partials.cols() != r * kStiffnessChunks)
    out.stiffness_partials.resize(r, r * kStiffnessChunks);
  const int* outer = K.outerIndexPtr();
  const int* inner = K.innerIndexPtr();
  const double* value = K.valuePtr();
  RowMatX& KU = out.stiffness_basis;
  // Split over threads from 2M multiply-adds in K's pass (about 750 vertices at 20 modes; the
  // threshold is not tuned), so small domains stay on one thread. Inside the domains' own
  // parallel loop it runs on the calling thread.
  for_each_index_static(kStiffnessChunks, static_cast<long>(K.nonZeros()) * r >= 2'000'000, [&](int c) {
    const int begin = static_cast<int>(static_cast<long>(n) * c / kStiffnessChunks);
    const int end = static_cast<int>(static_cast<long>(n) * (c + 1) / kStiffnessChunks);
    for (int k = begin; k < end; ++k) {
      auto row = KU.row(k);
      row.setZero();
      for (int p = outer[k]; p < outer[k + 1]; ++p) row.noalias() += value[p] * Ur.row(inner[p]);
    }
    auto S = out.stiffness_partials.middleCols(static_cast<Eigen::Index>(c) * r, r);
    S.setZero();
    for (int b = begin; b < end; b += kStiffnessBlock) {
      const int len = std::min(kStiffnessBlock, end - b);
      // Rows b .. b + len of Ur and KU, as r × len column-major blocks (Urᵀ, (Kᵀ U)ᵀ).
      const Eigen::Map<const MatX> A(Ur.data() + static_cast<Eigen::Index>(b) * r, r, len);
      const Eigen::Map<const MatX> B(KU.data() + static_cast<Eigen::Index>(b) * r, r, len);
      S.noalias() += A.lazyProduct(B.transpose());
    }
  });
  out.stiffness.setZero(r, r);
  for (int c = 0; c < kStiffnessChunks; ++c) out.stiffness += out.stiffness_partials.middleCols(static_cast<Eigen::Index>(c) * r, r);
}

// Which of domain i's vertices the step reads when its forces come from rules: the domain
// rule's and, for every group it owns a slot of, that group rule's. Every vertex when any of
// them is evaluated exactly, or when the inertia terms sum over all vertices (exact inertia,
// the full tangent's fictitious Jacobian), or for the spring baseline.
void update_needed_vertices(const SubspaceModel& model, int i, DomainForces& out) {
  const CubatureData* cub = model.cubature.get();
  if (out.local_needed_for == cub && cub) return;
  out.local_needed_for = cub;
  out.local_all = true;
  out.local_needed.clear();
  if (!cub || cub->domain.empty() || cub->domain[i].elements.empty() || model.inertia != InertiaModel::Paper ||
      model.full_tangent || !model.body_vertex.empty())
    return;
  const FemAssembly& fem = *model.domain_assembly[i];
  std::vector<char> used(fem.vertex_count, 0);
  for (int e : cub->domain[i].elements)
    for (int v : fem.tets[e]) used[v] = 1;
  for (std::size_t g = 0; g < model.groups.size(); ++g) {
    const CouplingGroup& grp = model.groups[g];
    const auto slot = std::find(grp.owners.begin(), grp.owners.end(), i);
    if (slot == grp.owners.end()) continue;
    if (!grp.springs.empty() || cub->group.empty() || cub->group[g].elements.empty()) return;  // exact
    const int s = static_cast<int>(slot - grp.owners.begin());
    for (int e : cub->group[g].elements)
      for (int v : grp.assembly->tets[e])
        if (grp.vertex_slot[v] == s) used[grp.vertex_local[v]] = 1;
  }
  for (int k = 0; k < fem.vertex_count; ++k)
    if (used[k]) out.local_needed.push_back(k);
  out.local_all = false;
}

}  // namespace

FullSpacePrediction full_space_prediction(const SubspaceModel& model, const std::vector<DomainRef>& domains,
                                          FullSpaceGuess guess, double h) {
  FullSpacePrediction p;
  if (guess == FullSpaceGuess::Start ||
      std::none_of(model.partition->domains.begin(), model.partition->domains.end(),
                   [](const DomainInfo& d) { return d.full_space; }))
    return p;
  const BodyMotion m = body_motion(domains);  // of the subspace domains with frames (zero without)
  p.h = h;
  p.c = m.com;
  p.turn = rotation_exp(h * m.w) - Mat3::Identity() - h * skew(m.w);
  return p;
}

void evaluate_domain_elasticity(const SubspaceModel& model, std::vector<DomainRef>& domains,
                                bool stiffness, bool project, WriteKey<DomainForces> key,
                                const FullSpacePrediction& prediction) {
  const int count = static_cast<int>(domains.size());
  std::size_t elements = 0;
  for (std::size_t i = 0; i < domains.size(); ++i)
    if (domains[i].r > 0)  // a rigid domain evaluates nothing
      elements += model.cubature && !model.cubature->domain.empty() ? 8 * model.cubature->domain[i].elements.size()
                                                                    : domains[i].info->elements.size();
  // Across domains when there are several (each domain's assembly then runs on one thread:
  // OpenMP does not nest), inside the one domain's assembly otherwise. Small bodies stay on
  // one thread: a parallel region costs more than their whole evaluation, and far more on
  // shared cores (measured: a 192-tet bar took 10× longer per step under ctest -j2).
  for_each_index_dynamic(static_cast<int>(count), count > 1 && elements >= kParallelBodyElements, [&](int i) {
    DomainRef& d = domains[i];
    DomainForces& out = d.forces_for(key);
    const FemAssembly& fem = *model.domain_assembly[i];
    if (d.r == 0) {
      // A rigid domain: its own elements keep their rest shape, so they hold no energy and
      // give no reduced force; only the coupling elements see it move. Its local positions
      // are the rest ones make_subspace_body set, and q never changes them.
      out.energy = 0.0;
      out.clamped_elements = out.inverted_elements = 0;
      return;
    }
    update_needed_vertices(model, i, out);
    if (!out.dof_column.empty()) {
      const VecX& rest = model.assembly->rest_x;
      for (std::size_t k = 0; k < d.info->vertices.size(); ++k)
        out.local_positions.segment<3>(3 * k) = rest_local(rest, *d.info, d.info->vertices[k]);
      for (std::size_t j = 0; j < out.dof_column.size(); ++j)
        if (const int c = out.dof_column[j]; c >= 0) out.local_positions[j] += out.dof_scale[j] * d.reduced->q[c];
      if (prediction.h != 0.0) {
        // World = local + the fixed frame's centre (R = I).
        out.start_positions = out.local_positions;
        for (std::size_t k = 0; k < d.info->vertices.size(); ++k) {
          Vec3 v = Vec3::Zero();
          bool free = false;
          for (int a = 0; a < 3; ++a)
            if (const int c = out.dof_column[3 * k + a]; c >= 0) v[a] = out.dof_scale[3 * k + a] * d.reduced->qd[c], free = true;
          if (!free) continue;  // pinned: stays
          Vec3 delta = prediction.offset(d.frame->c + out.start_positions.segment<3>(3 * k), v);
          for (int a = 0; a < 3; ++a)
            if (out.dof_column[3 * k + a] < 0) delta[a] = 0.0;  // a pinned dof
          out.local_positions.segment<3>(3 * k) += delta;
        }
      }
    } else if (out.local_all || !d.rows) {
      compute_local_positions(model.assembly->rest_x, *d.info, *d.basis, d.reduced->q, out.local_positions);
    } else {
      // A few hundred vertices' contiguous rows instead of streaming all of U (≈0.9 MB a domain).
      const VecX& rest = model.assembly->rest_x;
      const bool fixed = with_fixed_modes(d.r, [&](auto R) {
        constexpr int r = decltype(R)::value;
        using Rows = Eigen::Matrix<double, 3, r, Eigen::RowMajor>;
        const Eigen::Matrix<double, r, 1> q = d.reduced->q;
        for (int k : out.local_needed)
          out.local_positions.segment<3>(3 * k).noalias() =
              rest_local(rest, *d.info, d.info->vertices[k]) +
              Eigen::Map<const Rows>(d.rows->data() + 3 * static_cast<Eigen::Index>(k) * r) * q;
      });
      if (!fixed)
        for (int k : out.local_needed)
          out.local_positions.segment<3>(3 * k).noalias() =
              rest_local(rest, *d.info, d.info->vertices[k]) + d.rows->middleRows<3>(3 * k) * d.reduced->q;
    }
    if (model.cubature && !model.cubature->domain.empty() && !model.cubature->domain[i].elements.empty()) {
      evaluate_domain_rule(model, i, d, model.cubature->domain[i], stiffness, project, key);
      return;
    }
    const AssemblyStats st =
        stiffness ? compute_forces_and_stiffness(fem, out.local_positions, out.vertex_force, out.vertex_stiffness, project)
                  : compute_elastic_forces(fem, out.local_positions, out.vertex_force);
    out.energy = out.linearised_energy = st.energy;
    out.clamped_elements = st.clamped_elements;
    out.inverted_elements = st.inverted_elements;
    if (!out.dof_column.empty() && prediction.h != 0.0)
      out.energy = compute_elastic_energy(fem, out.start_positions);  // at the step's own state
    if (!out.dof_column.empty()) {
      // Full-space domain: Uᵀf and UᵀKU entry by entry (U = M^(-1/2) on the free dofs).
      out.internal.setZero();
      for (std::size_t i = 0; i < out.dof_column.size(); ++i)
        if (out.dof_column[i] >= 0) out.internal[out.dof_column[i]] = out.dof_scale[i] * out.vertex_force[i];
      if (stiffness) {
        // (s_i K_ij s_j + s_j K_ji s_i) / 2: the bits symmetrize() gave on the dense block.
        const SparseMat& K = out.vertex_stiffness;
        const double* k = K.valuePtr();
        const VecX& s = out.dof_scale;
        for (int j = 0; j < K.outerSize(); ++j)
          for (int p = K.outerIndexPtr()[j]; p < K.outerIndexPtr()[j + 1]; ++p) {
            const int i = K.innerIndexPtr()[p];
            if (out.dof_column[i] < 0 || out.dof_column[j] < 0) {
              out.dof_stiffness[p] = 0.0;
              continue;
            }
            const double a = s[i] * k[p] * s[j];
            out.dof_stiffness[p] = i == j ? a : 0.5 * (a + s[j] * k[out.dof_transpose[p]] * s[i]);
          }
      }
      return;
    }
    const MatX& U = d.basis->U;
    out.internal.noalias() = U.transpose() * out.vertex_force;
    if (stiffness) {
      // Vertex-pair blocks summed over the elements first (the sparse K), then projected
      // once: nnz(K)·r + 3n·r² flops instead of (144 r + 12 r²) per element (DESIGN §5).
      if (d.rows && d.rows->rows() == U.rows() && d.rows->cols() == d.r) {
        project_exact_stiffness(out.vertex_stiffness, *d.rows, out);
      } else {
        // (No row-major basis: never after the body's build.) Coefficient-wise (r × r dot
        // products): Eigen's blocked GEMM would allocate its packing buffers on every call.
        out.stiffness_basis.noalias() = out.vertex_stiffness * U;
        out.stiffness.noalias() = U.transpose().lazyProduct(out.stiffness_basis);
      }
      symmetrize(out.stiffness);
    }
  });
}

StepStatus DomainElasticity::run(Access<reads, writes> registry, const StepContext& ctx) {
  return for_each_body_in_domains<UnifiedSystem, const FemModel>(
      registry, [&](Entity, const SubspaceModel& model, UnifiedSystem& sys, const FemModel& fem) {
        StepStatus status;
        thread_local std::vector<DomainRef> domains;
        gather_domains(registry, model, *model.partition, domains);
        // Rayleigh βK must dissipate, so a body with β > 0 always uses the projected stiffness.
        sys.project_stiffness = fem.damping.beta != 0.0;
        sys.prediction = full_space_prediction(model, domains, registry.context<const WorldSettings>().full_space_guess, ctx.h);
        evaluate_domain_elasticity(model, domains, true, sys.project_stiffness, registry.key<DomainForces>(),
                                   sys.prediction);
        for (const DomainRef& d : domains)
          if (d.forces->clamped_elements > 0) status.set(StepFlag::ElementsClamped);
        return status;
      });
}

}  // namespace quilt
