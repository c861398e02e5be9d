#include "systems/bake/cubature_bake.hpp"

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>
#include <chrono>
#include <deque>
#include <mutex>
#include <random>
#include <utility>

#include "quilt/components/full_space_state.hpp"
#include "quilt/components/full_space_workspace.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/tet_kernel.hpp"
#include "quilt/engine/linalg/nnls.hpp"
#include "quilt/engine/util/hash.hpp"
#include "systems/bake/cubature_optimization.hpp"
#include "systems/reference/full_space_implicit.hpp"
#include "systems/step/cubature_evaluation.hpp"
#include "systems/step/domain_kinematics.hpp"

namespace quilt {

namespace {

constexpr double kTrainingDt = 1.0 / 60.0;
constexpr int kStepsPerPose = 4;
constexpr int kStepsPerForce = 12;

// A body's domains with their state taken from one pose (frames and q live in `frames`/`reduced`).
struct PoseDomains {
  std::vector<RigidFrame> frames;
  std::vector<ReducedState> reduced;
  std::vector<DomainForces> forces;  // only local_positions is used
  std::vector<DomainRef> refs;

  PoseDomains(Registry& registry, const SubspaceModel& model) {
    refs = gather_domains(registry, model, *model.partition);
    frames.resize(refs.size());
    reduced.resize(refs.size());
    forces.resize(refs.size());
    for (std::size_t i = 0; i < refs.size(); ++i) {
      frames[i] = *refs[i].frame;
      reduced[i] = *refs[i].reduced;
      refs[i].frame = &frames[i];
      refs[i].reduced = &reduced[i];
      refs[i].forces = &forces[i];
    }
  }
  void set(const SubspaceModel& model, const TrainingPose& p) {
    for (std::size_t i = 0; i < refs.size(); ++i) {
      frames[i].c = p.c[i];
      frames[i].R = p.R[i];
      reduced[i].q = p.q[i];
      compute_local_positions(model.assembly->rest_x, *refs[i].info, *refs[i].basis, p.q[i], forces[i].local_positions);
    }
  }
};

// Column of element j of domain d over the poses: U_eᵀ f_e(x̃_p) / ‖b_p‖, stacked; with the
// exact linear part, of the element's nonlinear remainder f_e + K_e(rest) u_e.
struct DomainTraining {
  const SubspaceModel* model;
  const FemAssembly* fem;
  const BasisData* basis;
  int r = 0;
  std::vector<VecX> local;  // per pose
  VecX scale;               // per pose 1/‖b_p‖ (of the whole force, also when fitting the remainder)
  VecX target;              // stacked, normalised
  /// The rows the element forces are projected on: U, or U K^(-1/2) for the energy-norm fit
  /// (so every column and the target are W Uᵀf with W = K^(-1/2) symmetric, at no extra cost).
  MatX rows;
  MatX K0;                  // Uᵀ K_own(rest) U
  double whole_norm = 0.0;  // of the stacked, scaled whole forces (the target's when no remainder)
  bool remainder = false;   // fit the nonlinear remainder (CubatureLinearPart::Exact)
  Mat9 C0 = Mat9::Zero();   // the material's rest tangent, for the remainder

  /// The element's column: of its whole force, or of its remainder when fitting that.
  void element(int j, int p, Eigen::Ref<VecX> out) const {
    Vec12 f;
    const auto Ue = element_force(j, p, f);
    if (remainder) f -= linear_element_force(C0, fem->rest[j], element_positions(j, p));
    out = Ue.transpose() * f;
  }

  /// Both: the whole force's column and the remainder's (one element evaluation).
  void element(int j, int p, Eigen::Ref<VecX> whole, Eigen::Ref<VecX> nonlinear) const {
    Vec12 f;
    const auto Ue = element_force(j, p, f);
    whole = Ue.transpose() * f;
    nonlinear = whole - Ue.transpose() * linear_element_force(C0, fem->rest[j], element_positions(j, p));
  }

 private:
  Vec12 element_positions(int j, int p) const {
    Vec12 xe;
    for (int a = 0; a < 4; ++a) xe.segment<3>(3 * a) = local[p].segment<3>(3 * fem->tets[j][a]);
    return xe;
  }
  // f_e at pose p, and the element's rows (12 × r).
  Eigen::Matrix<double, 12, Eigen::Dynamic> element_force(int j, int p, Vec12& f) const {
    Eigen::Matrix<double, 12, Eigen::Dynamic> Ue(12, r);
    for (int a = 0; a < 4; ++a) Ue.middleRows<3>(3 * a) = rows.middleRows<3>(3 * fem->tets[j][a]);
    f = compute_element(fem->material, fem->rest[j], element_positions(j, p), kForce).force;
    return Ue;
  }
};

DomainTraining domain_training(const SubspaceModel& model, PoseDomains& pd, int d,
                               const std::vector<TrainingPose>& poses, CubatureFit fit,
                               CubatureLinearPart linear) {
  DomainTraining t;
  t.model = &model;
  t.fem = model.domain_assembly[d].get();
  t.basis = pd.refs[d].basis;
  t.r = pd.refs[d].r;
  t.rows = t.basis->U;
  if (t.r > 0) {
    VecX f;
    SparseMat K_own = t.fem->pattern;
    compute_forces_and_stiffness(*t.fem, t.fem->rest_x, f, K_own, /*project_psd=*/false);
    t.K0 = t.basis->U.transpose() * (K_own * t.basis->U);
    t.K0 = (0.5 * (t.K0 + t.K0.transpose())).eval();
  }
  if (fit == CubatureFit::Energy && t.r > 0) {
    // W = K^(-1/2), K = Uᵀ K_own U the domain's reduced stiffness at rest: ‖W δf‖ = ‖δf‖_K⁻¹.
    // Measured on the paper's beam (2 domains × 20 modes, reduced training, domain rules of 200
    // samples at tolerance 0.02; RMS error/diagonal against full space, exact forces 2.61e-4):
    // seeds 1–4 gave 5.8e-3, 1.6e-3, 3.8e-3, 1.8e-3 with the force norm and 6.2e-4, 4.9e-4,
    // 4.7e-4, 8.0e-4 with this one; K⁻¹ itself (the displacement norm) 6.3e-3 (all with the
    // rule integrating the linear part too).
    Eigen::SelfAdjointEigenSolver<MatX> eig(t.K0);
    // A mode the domain's own elements do not strain (vertices on no own element) has λ ≈ 0:
    // clamp it at 1e-6 of the stiffest (a weight at most 1e3 over it), so such a direction
    // cannot take over the fit. The beams' results above are the same with 1e-8.
    const VecX lam = eig.eigenvalues().cwiseMax(1e-6 * eig.eigenvalues().maxCoeff());
    t.rows = t.basis->U * (eig.eigenvectors() * lam.cwiseSqrt().cwiseInverse().asDiagonal() * eig.eigenvectors().transpose());
  }
  t.remainder = linear == CubatureLinearPart::Exact && t.r > 0;
  if (t.remainder) t.C0 = rest_tangent(t.fem->material);
  const int P = static_cast<int>(poses.size());
  t.target.setZero(P * t.r);
  t.scale.setZero(P);
  VecX whole(t.r), g(t.r), gr(t.r);
  for (int p = 0; p < P; ++p) {
    pd.set(model, poses[p]);
    t.local.push_back(pd.forces[d].local_positions);
    auto b = t.target.segment(p * t.r, t.r);
    whole.setZero();
    for (int j = 0; j < static_cast<int>(t.fem->tets.size()); ++j) {
      if (t.remainder) {
        t.element(j, p, g, gr);
        b += gr;
      } else {
        t.element(j, p, g);
      }
      whole += g;
    }
    // Each pose is scaled by its whole force also when the remainder is fitted, so a pose that
    // barely leaves the linear range (a small remainder) is not blown up to count like the rest.
    const double n = whole.norm();
    t.scale[p] = n > 0 ? 1.0 / n : 0.0;
    if (t.remainder) b *= t.scale[p];
    else b = t.scale[p] * whole;
    if (n > 0) t.whole_norm += 1.0;
  }
  t.whole_norm = std::sqrt(t.whole_norm);
  return t;
}

// ΔK = K₀ − Σ_j w_j U_eᵀK_e(rest)U_e (ElementRule::linear_correction).
MatX linear_correction(const DomainTraining& t, const ElementRule& rule) {
  MatX dK = t.K0;
  Eigen::Matrix<double, 12, Eigen::Dynamic> Ue(12, t.r);
  for (std::size_t j = 0; j < rule.elements.size(); ++j) {
    const int e = rule.elements[j];
    const auto& tet = t.fem->tets[e];
    Vec12 xe;
    for (int a = 0; a < 4; ++a) {
      xe.segment<3>(3 * a) = t.fem->rest_x.segment<3>(3 * tet[a]);
      Ue.middleRows<3>(3 * a) = t.basis->U.middleRows<3>(3 * tet[a]);
    }
    const Mat12 Ke = compute_element(t.fem->material, t.fem->rest[e], xe, kStiffness).stiffness;
    dK.noalias() -= rule.weights[static_cast<Eigen::Index>(j)] * (Ue.transpose() * (Ke * Ue));
  }
  return 0.5 * (dK + dK.transpose());
}

// Column of element j of a group over the poses: G_eᵀ f_e with each owner's F, f, τ rows
// normalised by that component's norm in the exact sum at the pose (paper Eq. 11).
struct GroupTraining {
  const CouplingGroup* grp;
  std::vector<char> free;       // per owner: has rigid rows
  std::vector<VecX> positions;  // per pose, group vertices
  std::vector<MatX> G;          // per pose
  std::vector<VecX> scale;      // per pose, per row
  VecX target;
  int dim = 0;

  void element(int j, int p, Eigen::Ref<VecX> out) const {
    const FemAssembly& fem = *grp->assembly;
    const auto& tet = fem.tets[j];
    Vec12 xe;
    MatX Ge(12, dim);
    for (int a = 0; a < 4; ++a) {
      xe.segment<3>(3 * a) = positions[p].segment<3>(3 * tet[a]);
      Ge.middleRows<3>(3 * a) = G[p].middleRows<3>(3 * tet[a]);
    }
    out = Ge.transpose() * compute_element(fem.material, fem.rest[j], xe, kForce).force;
  }
};

GroupTraining group_training(const SubspaceModel& model, PoseDomains& pd, int g,
                             const std::vector<TrainingPose>& poses) {
  GroupTraining t;
  t.grp = &model.groups[g];
  t.dim = t.grp->dimension;
  for (int o : t.grp->owners) t.free.push_back(pd.refs[o].nq > pd.refs[o].r ? 1 : 0);
  const int P = static_cast<int>(poses.size());
  t.target.setZero(P * t.dim);
  CouplingTerms c;
  c.group = g;
  c.positions.setZero(3 * t.grp->assembly->vertex_count);
  c.G.setZero(3 * t.grp->assembly->vertex_count, t.dim);
  VecX e(t.dim);
  for (int p = 0; p < P; ++p) {
    pd.set(model, poses[p]);
    fill_group_kinematics(*t.grp, pd.refs, c);
    t.positions.push_back(c.positions);
    t.G.push_back(c.G);
    auto b = t.target.segment(p * t.dim, t.dim);
    for (int j = 0; j < static_cast<int>(t.grp->assembly->tets.size()); ++j) {
      t.element(j, p, e);
      b += e;
    }
    VecX s = VecX::Zero(t.dim);
    for (std::size_t o = 0; o < t.grp->owners.size(); ++o) {
      const DomainRef& d = pd.refs[t.grp->owners[o]];
      const int off = t.grp->owner_offset[o];
      auto norm_block = [&](int begin, int size) {
        const double n = b.segment(begin, size).norm();
        s.segment(begin, size).setConstant(n > 0 ? 1.0 / n : 0.0);
      };
      norm_block(off, d.r);
      if (d.nq > d.r) {
        norm_block(off + d.r, 3);
        norm_block(off + d.r + 3, 3);
      }
    }
    b.array() *= s.array();
    t.scale.push_back(s);
  }
  return t;
}

// Non-uniform weights on the uniform rule's elements: one NNLS per component (each owner's F
// rows; all rigid rows, f and τ of every owner, together). One set for the rigid rows keeps
// each element's net force and net torque zero, Σ(cᵢ × fᵢ + τᵢ) = 0, so the body's momenta
// are kept; separate f and τ sets (DESIGN §2's first reading) leave the torque error
// (w_f − w_τ)(cᵢ − cⱼ) × fᵢ per element.
void add_component_weights(const GroupTraining& t, const std::function<void(int, Eigen::Ref<VecX>)>& column,
                           ElementRule& rule) {
  const CouplingGroup& grp = *t.grp;
  const int dim = t.dim;
  rule.row_component.assign(dim, 0);
  int components = static_cast<int>(grp.owners.size());
  const int f_comp = components, tau_comp = components;
  bool any_free = false;
  for (std::size_t o = 0; o < grp.owners.size(); ++o) {
    const int off = grp.owner_offset[o];
    const int nq = (o + 1 < grp.owners.size() ? grp.owner_offset[o + 1] : dim) - off;
    // An owner's block is [F (r); f (3); τ (3)] when free, [F] when anchored.
    const bool free_owner = t.free[o];
    const int rr = free_owner ? nq - 6 : nq;
    for (int k = 0; k < rr; ++k) rule.row_component[off + k] = static_cast<int>(o);
    if (free_owner) {
      any_free = true;
      for (int k = 0; k < 3; ++k) rule.row_component[off + rr + k] = f_comp, rule.row_component[off + rr + 3 + k] = tau_comp;
    }
  }
  if (any_free) components += 1;
  const int P = static_cast<int>(t.target.size()) / dim;
  const int n = static_cast<int>(rule.elements.size());
  MatX A(t.target.size(), n);
  for (int j = 0; j < n; ++j) column(rule.elements[j], A.col(j));
  rule.component_weights.assign(components, rule.weights);
  for (int comp = 0; comp < components; ++comp) {
    std::vector<Eigen::Index> rows;
    for (int p = 0; p < P; ++p)
      for (int row = 0; row < dim; ++row)
        if (rule.row_component[row] == comp) rows.push_back(static_cast<Eigen::Index>(p) * dim + row);
    if (rows.empty()) continue;
    MatX Ac(rows.size(), n);
    VecX bc(rows.size());
    for (std::size_t i = 0; i < rows.size(); ++i) {
      Ac.row(static_cast<Eigen::Index>(i)) = A.row(rows[i]);
      bc[static_cast<Eigen::Index>(i)] = t.target[rows[i]];
    }
    rule.component_weights[comp] = solve_nnls(Ac, bc).x;
  }
}

// `extra(p, approx_p)`, when given, adds what the rule carries besides its elements (a domain
// rule's exact linear part) to pose p's approximation.
template <class Training>
double rule_error(const Training& t, int rows, const ElementRule& rule, int poses,
                  const std::function<void(int, int, Eigen::Ref<VecX>)>& element_scaled,
                  const std::function<void(int, Eigen::Ref<VecX>)>& extra = {}) {
  VecX approx = VecX::Zero(t.target.size()), g(rows), w(rows);
  for (int p = 0; p < poses; ++p) {
    if (extra) extra(p, approx.segment(p * rows, rows));
    for (std::size_t j = 0; j < rule.elements.size(); ++j) {
      element_scaled(rule.elements[j], p, g);
      if (rule.component_weights.empty()) {
        w.setConstant(rule.weights[static_cast<Eigen::Index>(j)]);
      } else {
        for (int row = 0; row < rows; ++row)
          w[row] = rule.component_weights[rule.row_component[row]][static_cast<Eigen::Index>(j)];
      }
      approx.segment(p * rows, rows) += w.cwiseProduct(g);
    }
  }
  const double n = t.target.norm();
  return n > 0 ? (approx - t.target).norm() / n : 0.0;
}

}  // namespace

namespace {

// The training states are full-space simulations (count × kStepsPerPose Newton steps: minutes on
// a 100K-tet mesh), yet they depend only on the mesh, material, damping, pins, which vertices
// each domain's random force pushes, count and seed — not on the bases or the rule being fitted.
// A process keeps the last few so that a sweep over modes or sample budgets (quilt bench pareto,
// tables) trains once per partition. Keyed by a hash of all of those inputs.
struct TrainingStateMemo {
  std::mutex mutex;
  std::deque<std::pair<std::uint64_t, std::shared_ptr<const std::vector<VecX>>>> entries;
  static constexpr std::size_t kKeep = 4;
};

TrainingStateMemo& training_state_memo() {
  static TrainingStateMemo memo;
  return memo;
}

std::shared_ptr<const std::vector<VecX>> training_states(const FemModel& fem, const Pins& pins,
                                                         const std::vector<DomainRef>& domains, int count,
                                                         int seed, const std::function<void(double)>& progress) {
  const FemAssembly& a = *fem.assembly;
  Hasher h;
  h.matrix(a.rest_x).vector(a.tets).matrix(fem.vertex_mass).vector(pins.vertices).matrix(pins.targets);
  h.value(a.material.model).value(a.material.youngs_modulus).value(a.material.poisson_ratio).value(a.material.density);
  h.value(fem.damping.alpha).value(fem.damping.beta).value(count).value(seed);
  h.value(domains.size());
  for (const DomainRef& d : domains) h.vector(d.info->vertices);
  const std::uint64_t key = h.digest();
  TrainingStateMemo& memo = training_state_memo();
  {
    std::lock_guard<std::mutex> lock(memo.mutex);
    for (const auto& e : memo.entries)
      if (e.first == key) return e.second;
  }
  const int n = static_cast<int>(fem.vertex_mass.size());
  FullSpaceState state;
  state.x = a.rest_x;
  state.v = VecX::Zero(3 * n);
  FullSpaceWorkspace ws;
  init_full_space_workspace(fem, pins, ws);
  WorldSettings settings;
  settings.newton_iterations = 8;
  std::mt19937_64 rng(static_cast<std::uint64_t>(seed));
  auto uniform = [&] { return static_cast<double>(rng() >> 11) * 0x1.0p-53; };  // [0, 1), portable
  VecX f_ext = VecX::Zero(3 * n);
  auto states = std::make_shared<std::vector<VecX>>();
  for (int step = 0; static_cast<int>(states->size()) < count; ++step) {
    if (step % kStepsPerForce == 0) {
      // A random acceleration of up to 2 g per domain, so neighbours push against each other.
      for (std::size_t d = 0; d < domains.size(); ++d) {
        Vec3 acc(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
        acc *= 2.0 * 9.81 * uniform() / std::max(acc.norm(), 1e-12);
        for (int v : domains[d].info->vertices) f_ext.segment<3>(3 * v) = fem.vertex_mass[v] * acc;
      }
    }
    const StepStatus st = step_full_space(fem, pins, f_ext, settings, kTrainingDt, state, ws);
    if (st.failed()) {
      state.v.setZero();  // keep sampling from the last valid pose
      continue;
    }
    if ((step + 1) % kStepsPerPose == 0) {
      states->push_back(state.x);
      if (progress) progress(static_cast<double>(states->size()) / count);
    }
  }
  std::lock_guard<std::mutex> lock(memo.mutex);
  memo.entries.emplace_back(key, states);
  if (memo.entries.size() > TrainingStateMemo::kKeep) memo.entries.pop_front();
  return states;
}

}  // namespace

void clear_training_state_memo() {
  TrainingStateMemo& memo = training_state_memo();
  std::lock_guard<std::mutex> lock(memo.mutex);
  memo.entries.clear();
}

std::vector<TrainingPose> sample_training_poses(Registry& registry, Entity body, int count, int seed,
                                                const std::function<void(double)>& progress) {
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  const FemModel& fem = registry.get<FemModel>(body);
  const Pins& pins = registry.get<Pins>(body);
  const PartitionData& part = *model.partition;
  const auto domains = gather_domains(registry, model, part);
  const auto states = training_states(fem, pins, domains, count, seed, progress);
  std::vector<TrainingPose> poses;
  for (const VecX& x : *states) {
    TrainingPose pose;
    for (const DomainRef& d : domains) {
      const DomainInfo& info = *d.info;
      const int nv = static_cast<int>(info.vertices.size());
      Vec3 c = info.rest_com;
      Mat3 R = Mat3::Identity();
      if (!info.anchored) {
        c.setZero();
        for (int v : info.vertices) c += fem.vertex_mass[v] * x.segment<3>(3 * v);
        c /= info.mass;
        Mat3 A = Mat3::Zero();
        for (int v : info.vertices)
          A += fem.vertex_mass[v] * (x.segment<3>(3 * v) - c) * rest_local(fem.assembly->rest_x, info, v).transpose();
        R = nearest_rotation(A);
      }
      VecX u(3 * nv);
      for (int k = 0; k < nv; ++k) {
        const int v = info.vertices[k];
        u.segment<3>(3 * k) = fem.vertex_mass[v] * (R.transpose() * (x.segment<3>(3 * v) - c) - rest_local(fem.assembly->rest_x, info, v));
      }
      pose.c.push_back(c);
      pose.R.push_back(R);
      pose.q.push_back(d.basis->U.transpose() * u);
    }
    poses.push_back(std::move(pose));
  }
  return poses;
}

double domain_rule_error(Registry& registry, Entity body, int d, const ElementRule& rule,
                         const std::vector<TrainingPose>& poses) {
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  PoseDomains pd(registry, model);
  // The whole force in the plain norm, the rule's exact linear part included: Σ w U_eᵀf_e − ΔK q.
  const DomainTraining t = domain_training(model, pd, d, poses, CubatureFit::Force, CubatureLinearPart::Rule);
  std::function<void(int, Eigen::Ref<VecX>)> linear;
  if (rule.linear_correction.size() > 0)
    linear = [&](int p, Eigen::Ref<VecX> a) { a -= t.scale[p] * (rule.linear_correction * poses[p].q[d]); };
  return rule_error(t, t.r, rule, static_cast<int>(poses.size()), [&](int j, int p, Eigen::Ref<VecX> out) {
    t.element(j, p, out);
    out *= t.scale[p];
  }, linear);
}

double group_rule_error(Registry& registry, Entity body, int g, const ElementRule& rule,
                        const std::vector<TrainingPose>& poses) {
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  PoseDomains pd(registry, model);
  const GroupTraining t = group_training(model, pd, g, poses);
  return rule_error(t, t.dim, rule, static_cast<int>(poses.size()), [&](int j, int p, Eigen::Ref<VecX> out) {
    t.element(j, p, out);
    out.array() *= t.scale[p].array();
  });
}

int training_pose_count(const CubatureSettingsDesc& s, const SubspaceModel& model) {
  if (s.training_poses > 0) return s.training_poses;
  int r = 0;  // full-space domains get no rule: their r does not count
  for (std::size_t d = 0; d < model.modes.size(); ++d)
    if (!model.partition->domains[d].full_space) r = std::max(r, model.modes[d]);
  return std::max(40, 2 * r);
}

Result<CubatureData> fit_cubature(Registry& registry, Entity body, const CubatureSettingsDesc& s,
                                  const std::vector<TrainingPose>& poses,
                                  const std::function<void(const std::string&, double)>& progress,
                                  double progress_start) {
  auto report = [&](const std::string& what, double f) {
    if (progress) progress(what, progress_start + (1.0 - progress_start) * f);
  };
  using clock = std::chrono::steady_clock;
  CubatureData out;
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  if (s.domain == DomainCubature::Exact && s.interface == InterfaceCubature::Exact) return out;
  if (!model.body_vertex.empty())
    return Error{"", 0, "cubature", "cubature is not available for method \"springs\""};
  const auto t0 = clock::now();
  PoseDomains pd(registry, model);
  CubatureSettings cs;
  cs.tolerance = s.tolerance;
  cs.max_samples = s.samples;
  cs.seed = static_cast<std::uint64_t>(s.seed);
  const int P = static_cast<int>(poses.size());
  if (s.domain == DomainCubature::Optimized) {
    for (std::size_t d = 0; d < pd.refs.size(); ++d) {
      report("cubature: domain " + std::to_string(d), 0.5 * static_cast<double>(d) / pd.refs.size());
      if (pd.refs[d].r == 0 || pd.refs[d].info->full_space) {
        // A rigid domain has no reduced force to fit; a full-space one is always exact (paper
        // §7: cuts change its elements, and a rule per vertex dof would save nothing).
        out.domain.emplace_back();
        continue;
      }
      const DomainTraining t = domain_training(model, pd, static_cast<int>(d), poses, s.fit, s.linear);
      VecX g(t.r);
      auto column = [&](int j, Eigen::Ref<VecX> col) {
        for (int p = 0; p < P; ++p) {
          t.element(j, p, g);
          col.segment(p * t.r, t.r) = t.scale[p] * g;
        }
      };
      CubatureSettings ds = cs;
      ds.min_samples = s.min_samples < 0 ? 3 * t.r : s.min_samples;  // see CubatureSettingsDesc::min_samples
      const CubatureResult r = optimize_cubature(column, static_cast<int>(t.fem->tets.size()), t.target, ds);
      ElementRule rule;
      rule.elements = r.elements;
      rule.weights = r.weights;
      // Relative to the whole force also when the remainder was fitted, so that it reads as before.
      rule.training_error = t.whole_norm > 0 ? r.relative_error * t.target.norm() / t.whole_norm : r.relative_error;
      if (t.remainder && !rule.elements.empty()) rule.linear_correction = linear_correction(t, rule);
      out.domain.push_back(std::move(rule));
    }
  }
  if (s.interface != InterfaceCubature::Exact) {
    for (std::size_t g = 0; g < model.groups.size(); ++g) {
      const auto& owners = model.groups[g].owners;
      const bool touches_full_space = std::any_of(owners.begin(), owners.end(), [&](int o) {
        return model.partition->domains[o].full_space;
      });
      if (!model.groups[g].assembly || touches_full_space) {
        out.group.emplace_back();  // coupling with a full-space domain is always exact (issue 17)
        continue;
      }
      report("cubature: interface group " + std::to_string(g), 0.5 + 0.5 * static_cast<double>(g) / model.groups.size());
      const int group_elements = static_cast<int>(model.groups[g].elements.size());
      if (s.min_samples < 0 && group_elements < 2 * model.groups[g].dimension) {
        // A rule of at least Σ nq elements would be more than half the group: it saves little,
        // and was measured to add most of the error on small interfaces (the TetGen beam's 96-
        // and 89-element interfaces, seed 4, domain rules of 4r: 3.65e-4 RMS error/diagonal with 52- and 46-element
        // rules, 2.79e-4 with interfaces exact, 2.78e-4 with exact forces throughout). Every
        // element at weight one: exact, through the rule's kernels.
        ElementRule all;
        all.elements.resize(static_cast<std::size_t>(group_elements));
        for (int j = 0; j < group_elements; ++j) all.elements[static_cast<std::size_t>(j)] = j;
        all.weights = VecX::Ones(group_elements);
        out.group.push_back(std::move(all));
        continue;
      }
      const GroupTraining t = group_training(model, pd, static_cast<int>(g), poses);
      VecX e(t.dim);
      auto column = [&](int j, Eigen::Ref<VecX> col) {
        for (int p = 0; p < P; ++p) {
          t.element(j, p, e);
          col.segment(p * t.dim, t.dim) = t.scale[p].cwiseProduct(e);
        }
      };
      CubatureSettings gs = cs;
      // No least size for larger groups: Σ nq elements did not change the hammock's error
      // (4.152e-3 against 4.150e-3 RMS error/diagonal) and made armadillo_101k's coupling 27%
      // more elements (1,586 against 1,250).
      gs.min_samples = std::max(s.min_samples, 0);
      const CubatureResult r = optimize_cubature(column, static_cast<int>(t.grp->assembly->tets.size()), t.target, gs);
      ElementRule rule;
      rule.elements = r.elements;
      rule.weights = r.weights;
      rule.training_error = r.relative_error;
      if (s.interface == InterfaceCubature::Nonuniform && !r.elements.empty()) add_component_weights(t, column, rule);
      out.group.push_back(std::move(rule));
    }
  }
  out.optimization_seconds = std::chrono::duration<double>(clock::now() - t0).count();
  report("cubature: done", 1.0);
  return out;
}

Result<CubatureData> bake_cubature(Registry& registry, Entity body, const CubatureSettingsDesc& s,
                                   const std::function<void(const std::string&, double)>& progress) {
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  if (s.domain == DomainCubature::Exact && s.interface == InterfaceCubature::Exact) return CubatureData{};
  if (!model.body_vertex.empty())
    return Error{"", 0, "cubature", "cubature is not available for method \"springs\""};
  const auto t0 = std::chrono::steady_clock::now();
  // Training is most of the time on a large body; it gets the first 70% of the bar, so the bar
  // moves while it runs instead of sitting at 0% for half an hour.
  constexpr double kTrainingShare = 0.7;
  const int count = training_pose_count(s, model);
  const std::string training = "cubature: " + std::to_string(count) + " full-space training poses";
  if (progress) progress(training, 0.0);
  const std::vector<TrainingPose> poses = sample_training_poses(registry, body, count, s.seed, [&](double f) {
    if (progress) progress(training, kTrainingShare * f);
  });
  const double training_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  auto out = fit_cubature(registry, body, s, poses, progress, kTrainingShare);
  if (out.ok()) out->training_seconds = training_seconds;
  return out;
}

}  // namespace quilt
