#include "systems/world/detail_levels.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <Eigen/Cholesky>

#include "quilt/components/basis.hpp"
#include "quilt/components/body.hpp"
#include "quilt/components/budget.hpp"
#include "quilt/components/detail_levels.hpp"
#include "quilt/components/domain.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/full_space_state.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/engine/math/types.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/reconstruction.hpp"
#include "systems/step/subspace_body.hpp"
#include "systems/world/body_builders.hpp"
#include "systems/world/budget_search.hpp"

namespace quilt {
namespace {

/// Moves the body's active layout into `into` (the components keep their moved-from shells).
void park(Registry& registry, Entity body, DetailLevel& into) {
  SubspaceModel& model = registry.get<SubspaceModel>(body);
  const std::vector<Entity> domains = model.domains;
  into.model = std::move(model);
  into.system = std::move(registry.get<UnifiedSystem>(body));
  into.basis.clear(), into.sandwich.clear(), into.forces.clear();
  for (Entity de : domains) {
    into.basis.push_back(std::move(registry.get<Basis>(de)));
    into.sandwich.push_back(std::move(registry.get<SandwichTerms>(de)));
    into.forces.push_back(std::move(registry.get<DomainForces>(de)));
  }
}

/// The reverse: `from`'s layout becomes the body's (and `from` is left empty).
void unpark(Registry& registry, Entity body, DetailLevel& from) {
  registry.get<SubspaceModel>(body) = std::move(from.model);
  registry.get<UnifiedSystem>(body) = std::move(from.system);
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  for (std::size_t i = 0; i < model.domains.size(); ++i) {
    registry.get<Basis>(model.domains[i]) = std::move(from.basis[i]);
    registry.get<SandwichTerms>(model.domains[i]) = std::move(from.sandwich[i]);
    registry.get<DomainForces>(model.domains[i]) = std::move(from.forces[i]);
  }
  from.model = SubspaceModel{};
  from.system = UnifiedSystem{};
  from.basis.clear(), from.sandwich.clear(), from.forces.clear();
}

/// U₀ᵀ M U_k over a domain's vertices (DomainInfo::vertices order, 3 rows each).
MatX mass_inner(const MatX& U0, const MatX& Uk, const DomainInfo& info, const VecX& vertex_mass) {
  MatX MUk = Uk;
  for (std::size_t k = 0; k < info.vertices.size(); ++k) MUk.middleRows<3>(3 * static_cast<Eigen::Index>(k)) *= vertex_mass[info.vertices[k]];
  return U0.transpose() * MUk;
}

}  // namespace

Status add_detail_levels(const SceneDesc& scene, const BodyDesc& desc, const CreateOptions& options, Warnings& warnings,
                         Registry& registry, Entity body, std::shared_ptr<const BudgetReference>* reference) {
  const std::vector<double>& targets = desc.budget.levels;
  if (targets.size() < 2) return Ok{};
  auto blame = [&](const std::string& why) { return Error{scene.path, 0, "body." + desc.name + ".budget.levels", why}; };
  DetailLevels dl;
  dl.distances = desc.budget.level_distances;
  dl.defer_share = desc.budget.level_energy_share;
  dl.levels.resize(targets.size());
  dl.levels[0].choice = registry.get<BudgetReport>(body);
  const std::vector<Entity> domains = registry.get<SubspaceModel>(body).domains;
  const int D = static_cast<int>(domains.size());
  std::vector<RigidFrame> frames;
  std::vector<ReducedState> reduced;
  for (Entity de : domains) frames.push_back(registry.get<RigidFrame>(de)), reduced.push_back(registry.get<ReducedState>(de));
  park(registry, body, dl.levels[0]);
  const SubspaceModel& finest = dl.levels[0].model;

  for (std::size_t k = 1; k < targets.size(); ++k) {
    // This level's budget: its error, on the finest level's partition, no domain above the
    // next finer level's count (a leading subset of it: the search truncates one pool).
    const BudgetReport& finer = dl.levels[k - 1].choice;
    BodyDesc dk = desc;
    dk.budget.error = targets[k];
    dk.budget.levels.clear();
    dk.budget.level_distances.clear();
    dk.budget.domain_counts.clear();
    if (dl.levels[0].choice.domain_count > 0) dk.budget.domain_counts = {dl.levels[0].choice.domain_count};
    dk.budget.single_domain = false;
    dk.basis.domain_modes.clear();
    for (int d = 0; d < D; ++d) dk.basis.domain_modes.emplace_back(d, finer.modes[static_cast<std::size_t>(d)]);
    std::map<std::string, std::string> bakes;
    auto choice = resolve_budget(scene, dk, options, warnings, bakes, reference);
    if (!choice.ok()) return blame("level " + std::to_string(k) + ": " + choice.error().to_string());
    bool nested = static_cast<int>(choice->modes.size()) == D;
    for (int d = 0; nested && d < D; ++d) nested = choice->modes[static_cast<std::size_t>(d)] <= finer.modes[static_cast<std::size_t>(d)];
    if (!nested) return blame("level " + std::to_string(k) + "'s choice does not nest in level " + std::to_string(k - 1) + "'s modes");

    // Built aside for its bases, sandwich terms and rules (cached like any bake).
    BodyDesc built = apply_budget(dk, choice.value());
    built.contact_enabled = false;
    built.render_surface.clear();
    CreateOptions with = options;
    for (auto& [name, bytes] : bakes) with.bakes.insert_or_assign(name, std::move(bytes));
    Registry aside;
    aside.set_context<WorldSettings>(scene.settings);
    Warnings aside_warnings;
    BodyBuild b{scene, built, with, aside_warnings, aside};
    if (auto st = build_body(b); !st.ok()) return blame("level " + std::to_string(k) + ": " + st.error().to_string());
    // Its own warnings (an empty cubature rule, say); the mesh's were the finest level's already.
    for (const std::string& w : aside_warnings)
      if (std::find(warnings.begin(), warnings.end(), w) == warnings.end())
        warnings.push_back("detail level " + std::to_string(k) + ": " + w);
    const SubspaceModel& am = aside.get<SubspaceModel>(b.entity);
    if (am.modes != choice->modes || static_cast<int>(am.domains.size()) != D)
      return blame("level " + std::to_string(k) + " builds other mode counts than its budget chose");

    // Its layout on the body's own domains, then parked.
    for (int d = 0; d < D; ++d) {
      registry.get<Basis>(domains[d]) = aside.get<Basis>(am.domains[d]);
      registry.get<SandwichTerms>(domains[d]) = aside.get<SandwichTerms>(am.domains[d]);
    }
    SubspaceBodyInputs in;
    in.method = desc.method;
    in.assembly = finest.assembly;
    in.partition = finest.partition;
    in.vertex_mass = finest.vertex_mass;
    in.domains = domains;
    in.spring_stiffness = finest.spring_stiffness;
    in.newton_iterations = am.newton_iterations;
    in.read_vertices = finest.read_vertices;
    make_subspace_body(registry, body, in, scene.settings);
    SubspaceModel& model = registry.get<SubspaceModel>(body);
    model.cubature = am.cubature;
    model.asymmetric = am.asymmetric;
    // The meshes are the finest level's (the same elements; only the bases differ).
    model.domain_assembly = finest.domain_assembly;
    if (model.groups.size() == finest.groups.size())
      for (std::size_t g = 0; g < model.groups.size(); ++g)
        if (model.groups[g].owners == finest.groups[g].owners) model.groups[g].assembly = finest.groups[g].assembly;
    dl.levels[k].choice = choice.value();
    if (const BakeReport* r = aside.try_get<BakeReport>(b.entity)) {
      dl.levels[k].bases_file = r->bases_file;
      dl.levels[k].cubature_file = r->cubature_file;
    }
    park(registry, body, dl.levels[k]);
  }

  // Level 0 back in place, with the state it had.
  unpark(registry, body, dl.levels[0]);
  for (int d = 0; d < D; ++d) registry.get<RigidFrame>(domains[d]) = frames[d], registry.get<ReducedState>(domains[d]) = reduced[d];
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  const PartitionData& part = *model.partition;

  // P_k and K̂₀ per domain; the bases must nest (P_kᵀ P_k = I), or a switch would lose motion.
  double defect = 0.0;
  int worst_level = 0, worst_domain = 0;
  for (int d = 0; d < D; ++d) {
    const DomainInfo& info = part.domains[d];
    const MatX& U0 = registry.get<Basis>(domains[d]).data->U;
    for (std::size_t k = 0; k < dl.levels.size(); ++k) {
      const MatX& Uk = k == 0 ? U0 : dl.levels[k].basis[d].data->U;
      MatX P = mass_inner(U0, Uk, info, model.vertex_mass);
      const double e = Uk.cols() > 0 ? (P.transpose() * P - MatX::Identity(Uk.cols(), Uk.cols())).cwiseAbs().maxCoeff() : 0.0;
      if (e > defect) defect = e, worst_level = static_cast<int>(k), worst_domain = d;
      dl.levels[k].in_finest.push_back(std::move(P));
    }
    // The domain's own elements at rest, in the local frame: K̂₀ = U₀ᵀ K U₀.
    const FemAssembly& own = *model.domain_assembly[d];
    VecX f;
    SparseMat K = own.pattern;  // compute_forces_and_stiffness fills a copy of the pattern
    if (U0.cols() > 0 && !own.tets.empty()) {
      compute_forces_and_stiffness(own, own.rest_x, f, K, false);
      dl.rest_stiffness.push_back(U0.transpose() * (K * U0));
    } else {
      dl.rest_stiffness.push_back(MatX::Zero(U0.cols(), U0.cols()));
    }
  }
  if (defect > 1e-6) {
    char buf[256];
    std::snprintf(buf, sizeof buf, "%s: body.%s.budget.levels: level %d's basis of domain %d is not within level 0's "
                  "(|PᵀP − I| = %.2g): a switch to it loses that part of the motion",
                  scene.path.c_str(), desc.name.c_str(), worst_level, worst_domain, defect);
    warnings.push_back(buf);
  }
  // Energy below round-off: a body at rest drops nothing (its quadratic forms are ~1e-30 J).
  // The floor is the kinetic energy of the body moving 1e-6 of its size per step.
  {
    const Mat3X rest = Eigen::Map<const Mat3X>(model.assembly->rest_x.data(), 3, model.assembly->rest_x.size() / 3);
    const double size = (rest.rowwise().maxCoeff() - rest.rowwise().minCoeff()).norm();
    const double speed = 1e-6 * size / scene.settings.dt;
    dl.rest_floor = 0.5 * model.vertex_mass.sum() * speed * speed;
  }
  registry.emplace<DetailLevels>(body, std::move(dl));
  return Ok{};
}

namespace {

/// Level b's q̇ of `domain` from level a's by the mass norm, P_bᵀ P_a q̇_a (UᵀMU = I and the
/// domains' vertex sets are disjoint, so this leaves the least kinetic energy behind).
VecX map_velocities(const DetailLevels& dl, int a, int b, int domain, const VecX& qd) {
  const MatX& Pa = dl.levels[static_cast<std::size_t>(a)].in_finest[static_cast<std::size_t>(domain)];
  const MatX& Pb = dl.levels[static_cast<std::size_t>(b)].in_finest[static_cast<std::size_t>(domain)];
  return Pb.transpose() * (Pa * qd);
}

/// Level b's q and q̇ of every domain from level a's, and the frames' shift. Going finer, the exact embedding P_bᵀ P_a q_a, frames kept.
/// Going coarser, the state closest to the current one in the energy norm of the whole body:
/// every domain's q_b and each free domain's frame shift (Δc, Δθ) together, since the
/// coupling tets between two domains are strained by any mismatch of their projections. On the
/// unstructured bar of the tests, sagging, level 0 → 2 raised the exact energy by 2.3× its
/// elastic energy projected one domain at a time, 2.1× jointly with the frames kept, 0.19×
/// with them free. With z = (q_b, Δc, Δθ) per domain and B the map into level a's unknowns
/// (q blocks T = P_aᵀ P_b, frame blocks I):
///   z = (BᵀK̃B + εI_frames)⁻¹ BᵀK̃ s₀,  s₀ = (q_a, 0, 0),
/// K̃ the last step's stiffness (domains' UᵀKU and coupling GᵀKG in the Q layout; before any
/// step, the domains' rest stiffness and no frame shift), ε a tiny weight that picks the least
/// shift along the body's own rigid motions (K̃'s null space for a free body).
struct Mapped {
  std::vector<VecX> q, qd;
  std::vector<Vec3> dc, dtheta;  ///< per domain, the frame's shift (world; zero when anchored)
};

Mapped map_state(const Registry& registry, Entity body, const DetailLevels& dl, int b) {
  Mapped out;
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  const UnifiedSystem& sys = registry.get<UnifiedSystem>(body);
  const PartitionData& part = *model.partition;
  const int a = dl.current;
  const std::size_t D = model.domains.size();
  auto P = [&](int level, std::size_t d) -> const MatX& { return dl.levels[static_cast<std::size_t>(level)].in_finest[d]; };
  std::vector<const ReducedState*> s(D);
  for (std::size_t d = 0; d < D; ++d) s[d] = &registry.get<ReducedState>(model.domains[d]);
  out.dc.assign(D, Vec3::Zero());
  out.dtheta.assign(D, Vec3::Zero());
  for (std::size_t d = 0; d < D; ++d) out.qd.push_back(map_velocities(dl, a, b, static_cast<int>(d), s[d]->qd));
  if (b < a) {  // finer: exact
    for (std::size_t d = 0; d < D; ++d) out.q.push_back(P(b, d).transpose() * (P(a, d) * s[d]->q));
    return out;
  }
  const bool stepped = sys.stiffness.rows() == model.dimension && model.dimension > 0 &&
                       sys.stiffness.cwiseAbs().maxCoeff() > 0.0;
  // Level b's unknowns z, laid out domain after domain: q_b, then Δc, Δθ for a free domain
  // (only after a step: before one there is no coupling stiffness to shift frames against).
  std::vector<int> at_b(D + 1, 0);
  for (std::size_t d = 0; d < D; ++d)
    at_b[d + 1] = at_b[d] + static_cast<int>(P(b, d).cols()) + (stepped && !part.domains[d].anchored ? 6 : 0);
  const int Na = model.dimension, Nb = at_b[D];
  VecX s0 = VecX::Zero(Na);
  MatX K = MatX::Zero(Na, Na), B = MatX::Zero(Na, Nb);
  for (std::size_t d = 0; d < D; ++d) {
    const int ra = model.modes[d], rb = static_cast<int>(P(b, d).cols());
    s0.segment(model.offset[d], ra) = s[d]->q;
    B.block(model.offset[d], at_b[d], ra, rb) = P(a, d).transpose() * P(b, d);
    if (stepped && !part.domains[d].anchored) B.block(model.offset[d] + ra, at_b[d] + rb, 6, 6).setIdentity();
    if (!stepped) K.block(model.offset[d], model.offset[d], ra, ra) = P(a, d).transpose() * dl.rest_stiffness[d] * P(a, d);
  }
  if (stepped) K = 0.5 * (sys.stiffness + sys.stiffness.transpose());
  VecX z = VecX::Zero(Nb);
  if (Nb > 0) {
    const MatX KB = K * B;
    MatX H = B.transpose() * KB;
    const double eps = 1e-9 * std::max(K.cwiseAbs().maxCoeff(), 1e-300);
    for (std::size_t d = 0; d < D; ++d)
      for (int k = at_b[d] + static_cast<int>(P(b, d).cols()); k < at_b[d + 1]; ++k) H(k, k) += eps;
    const Eigen::LDLT<MatX> ldlt(H);
    if (ldlt.info() == Eigen::Success && ldlt.vectorD().minCoeff() > 0.0) {
      z = ldlt.solve(KB.transpose() * s0);
    } else {  // no energy norm to speak of: the mass norm, frames kept
      for (std::size_t d = 0; d < D; ++d)
        z.segment(at_b[d], P(b, d).cols()) = P(b, d).transpose() * (P(a, d) * s[d]->q);
    }
  }
  for (std::size_t d = 0; d < D; ++d) {
    const int rb = static_cast<int>(P(b, d).cols());
    out.q.push_back(z.segment(at_b[d], rb));
    if (at_b[d + 1] - at_b[d] == rb + 6) {
      out.dc[d] = z.segment<3>(at_b[d] + rb);
      out.dtheta[d] = z.segment<3>(at_b[d] + rb + 3);
    }
  }
  return out;
}

/// The frame after the switch's shift: c' = c + Δc, R' = exp([Δθ]×) R (world), the same world
/// ω_prev.
RigidFrame shifted(const RigidFrame& fr, const Vec3& dc, const Vec3& dtheta) {
  RigidFrame out = fr;
  if (dc == Vec3::Zero() && dtheta == Vec3::Zero()) return out;
  out.c += dc;
  out.R = rotation_exp(dtheta) * fr.R;
  out.w_local_prev = out.R.transpose() * (fr.R * fr.w_local_prev);
  return out;
}

/// Every vertex's position and velocity (3n, body ids) with the given frames, bases and states:
/// x = c + R(X̂ + U q), v = v_c + ω × R(X̂ + U q) + R U q̇. reconstruct_body's kinematics, for a
/// state that is not the registry's (the candidate a switch would leave, judged before it is made).
void reconstruct_with(const SubspaceModel& model, const std::vector<RigidFrame>& frames, const std::vector<const MatX*>& U,
                      const std::vector<VecX>& q, const std::vector<VecX>& qd, VecX& x, VecX& v) {
  const PartitionData& part = *model.partition;
  const VecX& rest = model.assembly->rest_x;
  x.resize(rest.size());
  v.resize(rest.size());
  for (std::size_t d = 0; d < frames.size(); ++d) {
    const DomainInfo& info = part.domains[d];
    const RigidFrame& fr = frames[d];
    const VecX u = *U[d] * q[d], ud = *U[d] * qd[d];
    for (std::size_t k = 0; k < info.vertices.size(); ++k) {
      const int vtx = info.vertices[k];
      const Vec3 rl = fr.R * (rest_local(rest, info, vtx) + u.segment<3>(3 * static_cast<Eigen::Index>(k)));
      x.segment<3>(3 * vtx) = fr.c + rl;
      v.segment<3>(3 * vtx) = fr.R * ud.segment<3>(3 * static_cast<Eigen::Index>(k)) + fr.v + fr.w.cross(rl);
    }
  }
}

}  // namespace

namespace {

/// The jump of the exact energy from the body's state to the candidate `m` at `level`.
LevelSwitchEnergy switch_energy(const Registry& registry, Entity body, int level, const Mapped& m, const Vec3& gravity) {
  // The exact energy (elastic of every tet, kinetic, gravitational) of the state now and of the
  // state the switch would leave: the quadratic model of the mapping misjudged it (K̃ lacks the
  // geometric terms of the frames' shift: on the tests' sagging bar it predicted 0.048 J for a
  // 0.177 J jump), and this is what the jump is. Two energy evaluations of the body.
  const DetailLevels& dl = registry.get<DetailLevels>(body);
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  const std::size_t D = model.domains.size();
  std::vector<RigidFrame> now(D), next(D);
  std::vector<const MatX*> Ua(D), Ub(D);
  std::vector<VecX> qa(D), qda(D);
  for (std::size_t d = 0; d < D; ++d) {
    now[d] = registry.get<RigidFrame>(model.domains[d]);
    next[d] = shifted(now[d], m.dc[d], m.dtheta[d]);
    Ua[d] = &registry.get<Basis>(model.domains[d]).data->U;
    Ub[d] = level == dl.current ? Ua[d] : &dl.levels[static_cast<std::size_t>(level)].basis[d].data->U;
    qa[d] = registry.get<ReducedState>(model.domains[d]).q;
    qda[d] = registry.get<ReducedState>(model.domains[d]).qd;
  }
  const FemAssembly& fem = *model.assembly;
  auto energy = [&](const VecX& x, const VecX& v, double* motion) {
    const double psi = compute_elastic_energy(fem, x);
    double kinetic = 0.0, potential = 0.0;
    for (Eigen::Index k = 0; k < model.vertex_mass.size(); ++k) {
      kinetic += 0.5 * model.vertex_mass[k] * v.segment<3>(3 * k).squaredNorm();
      potential -= model.vertex_mass[k] * gravity.dot(x.segment<3>(3 * k));
    }
    if (motion) *motion = psi + kinetic;
    return psi + kinetic + potential;
  };
  VecX x, v;
  LevelSwitchEnergy out;
  reconstruct_with(model, now, Ua, qa, qda, x, v);
  const double before = energy(x, v, &out.motion);
  reconstruct_with(model, next, Ub, m.q, m.qd, x, v);
  out.jump = std::abs(energy(x, v, nullptr) - before);
  return out;
}

}  // namespace

LevelSwitchEnergy level_switch_energy(const Registry& registry, Entity body, int level, const Vec3& gravity) {
  return switch_energy(registry, body, level, map_state(registry, body, registry.get<DetailLevels>(body), level), gravity);
}

Result<bool> request_detail_level(Registry& registry, Entity body, int level, const Vec3& gravity, bool force) {
  DetailLevels* dl = registry.try_get<DetailLevels>(body);
  if (!dl) {
    if (level == 0) return true;
    return Error{"", 0, "", "the body has no detail levels ([body.budget] levels = [...])"};
  }
  const int count = static_cast<int>(dl->levels.size());
  if (level < 0 || level >= count)
    return Error{"", 0, "", "level " + std::to_string(level) + " does not exist (levels 0 to " + std::to_string(count - 1) + ")"};
  const int a = dl->current;
  if (level == a) {
    dl->requested = -1;
    return true;
  }
  // The state in the new level's coordinates, taken before the layouts move.
  Mapped m = map_state(registry, body, *dl, level);
  if (level > a && !force) {
    const LevelSwitchEnergy e = switch_energy(registry, body, level, m, gravity);
    if (e.jump > dl->defer_share * e.motion && e.jump > dl->rest_floor) {
      dl->requested = level;
      return false;
    }
  }
  const std::vector<Entity> domains = registry.get<SubspaceModel>(body).domains;
  // The stability check's history goes with the body, not with the level.
  const UnifiedSystem& was = registry.get<UnifiedSystem>(body);
  const double peak = was.peak_energy, work = was.work_done, reference = was.reference_energy;
  park(registry, body, dl->levels[static_cast<std::size_t>(a)]);
  unpark(registry, body, dl->levels[static_cast<std::size_t>(level)]);
  UnifiedSystem& sys = registry.get<UnifiedSystem>(body);
  sys.peak_energy = peak, sys.work_done = work, sys.reference_energy = reference;
  dl->current = level;
  dl->requested = -1;
  for (std::size_t d = 0; d < domains.size(); ++d) {
    ReducedState& s = registry.get<ReducedState>(domains[d]);
    s.q = std::move(m.q[d]);
    s.qd = std::move(m.qd[d]);
    RigidFrame& fr = registry.get<RigidFrame>(domains[d]);
    fr = shifted(fr, m.dc[d], m.dtheta[d]);
  }
  const SubspaceModel& now = registry.get<SubspaceModel>(body);
  for (DomainRef& d : gather_domains(registry, now, *now.partition))
    compute_local_positions(now.assembly->rest_x, *d.info, *d.basis, d.reduced->q,
                            d.forces_for(FullAccess(registry).key<DomainForces>()).local_positions);
  reconstruct_body(registry, now, nullptr, registry.get<FullSpaceState>(body));
  return true;
}

LevelUpdate update_detail_levels(Registry& registry, const std::vector<Entity>& bodies, const std::optional<Vec3>& point,
                                 const Vec3& gravity) {
  LevelUpdate out;
  for (Entity body : bodies) {
    DetailLevels* dl = registry.try_get<DetailLevels>(body);
    if (!dl) continue;
    int want = dl->requested;
    if (point && !dl->distances.empty()) {
      // The body's centre: its domains' centres of mass, mass-weighted.
      const SubspaceModel& model = registry.get<SubspaceModel>(body);
      Vec3 c = Vec3::Zero();
      double m = 0.0;
      for (std::size_t d = 0; d < model.domains.size(); ++d) {
        const double md = model.partition->domains[d].mass;
        c += md * registry.get<RigidFrame>(model.domains[d]).c;
        m += md;
      }
      const double dist = m > 0.0 ? (c / m - *point).norm() : 0.0;
      const int cur = dl->current;
      auto level_at = [&](double scale) {
        int k = 0;
        for (double d : dl->distances) k += dist >= d * scale ? 1 : 0;
        return k;
      };
      const int raw = level_at(1.0);
      if (raw > cur) want = std::max(cur, level_at(1.1));        // coarser: 10% past the boundary
      else if (raw < cur) want = std::min(cur, level_at(1.0 / 1.1));  // finer: 10% inside it
      else want = cur;
      if (want == cur) dl->requested = -1;
    }
    if (want < 0 || want == dl->current) continue;
    auto made = request_detail_level(registry, body, want, gravity, false);
    if (!made.ok()) continue;
    if (made.value()) ++out.switched;
    else ++out.deferred;
  }
  return out;
}

}  // namespace quilt
