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

double quadratic(const MatX& K, const VecX& p) { return 0.5 * p.dot(K * p); }

}  // namespace

Status add_detail_levels(const SceneDesc& scene, const BodyDesc& desc, const CreateOptions& options, Warnings& warnings,
                         Registry& registry, Entity body) {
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
    auto choice = resolve_budget(scene, dk, options, warnings, bakes);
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

/// Level b's q of every domain from level a's, and what the dropped modes hold. Going finer,
/// the exact embedding P_bᵀ P_a q_a. Going coarser, the q_b closest to q_a in the energy norm
/// of the whole body — every domain together, since the coupling tets between two domains
/// are strained by any mismatch of their projections (projected one by one, the unstructured
/// bar of the tests gained 3.3× its elastic energy at one switch; jointly, 3.1×, which the
// estimate below predicts to 1%: the frames staying put is what strains the coupling tets): q_b = (TᵀKT)⁻¹ TᵀK q_a,
/// T = blockdiag(P_aᵀ P_b), K the q rows and columns of the last step's K̃ (domains' UᵀKU and
/// coupling GᵀKG; before any step, the domains' rest stiffness). Held: ½ eᵀKe, e = q_a − T q_b.
struct Mapped {
  std::vector<VecX> q, qd;
  double held = 0.0, elastic = 0.0;
};

Mapped map_state(const Registry& registry, Entity body, const DetailLevels& dl, int b) {
  Mapped out;
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  const UnifiedSystem& sys = registry.get<UnifiedSystem>(body);
  const int a = dl.current;
  const std::size_t D = model.domains.size();
  std::vector<const ReducedState*> s(D);
  for (std::size_t d = 0; d < D; ++d) s[d] = &registry.get<ReducedState>(model.domains[d]);
  for (std::size_t d = 0; d < D; ++d) {
    out.qd.push_back(map_velocities(dl, a, b, static_cast<int>(d), s[d]->qd));
    const VecX kept = dl.levels[static_cast<std::size_t>(b)].in_finest[d] * out.qd.back();
    const VecX v = dl.levels[static_cast<std::size_t>(a)].in_finest[d] * s[d]->qd;
    out.held += 0.5 * (v - kept).squaredNorm();
  }
  // Level a's q stacked, its K, and T.
  std::vector<int> at_a(D + 1, 0), at_b(D + 1, 0);
  for (std::size_t d = 0; d < D; ++d) {
    at_a[d + 1] = at_a[d] + static_cast<int>(s[d]->q.size());
    at_b[d + 1] = at_b[d] + static_cast<int>(dl.levels[static_cast<std::size_t>(b)].in_finest[d].cols());
  }
  VecX q(at_a[D]);
  for (std::size_t d = 0; d < D; ++d) q.segment(at_a[d], at_a[d + 1] - at_a[d]) = s[d]->q;
  MatX K = MatX::Zero(at_a[D], at_a[D]);
  const bool stepped = sys.stiffness.rows() == model.dimension && sys.stiffness.cwiseAbs().maxCoeff() > 0.0;
  for (std::size_t i = 0; i < D; ++i) {
    const int ri = at_a[i + 1] - at_a[i];
    if (!stepped) {
      const MatX& Pa = dl.levels[static_cast<std::size_t>(a)].in_finest[i];
      K.block(at_a[i], at_a[i], ri, ri) = Pa.transpose() * dl.rest_stiffness[i] * Pa;
      continue;
    }
    for (std::size_t j = 0; j < D; ++j)
      K.block(at_a[i], at_a[j], ri, at_a[j + 1] - at_a[j]) =
          sys.stiffness.block(model.offset[i], model.offset[j], ri, at_a[j + 1] - at_a[j]);
  }
  K = 0.5 * (K + K.transpose()).eval();
  out.elastic = quadratic(K, q);
  if (b < a) {  // finer: exact
    for (std::size_t d = 0; d < D; ++d) {
      const MatX& Pa = dl.levels[static_cast<std::size_t>(a)].in_finest[d];
      const MatX& Pb = dl.levels[static_cast<std::size_t>(b)].in_finest[d];
      out.q.push_back(Pb.transpose() * (Pa * s[d]->q));
    }
    return out;
  }
  MatX T = MatX::Zero(at_a[D], at_b[D]);
  for (std::size_t d = 0; d < D; ++d) {
    const MatX& Pa = dl.levels[static_cast<std::size_t>(a)].in_finest[d];
    const MatX& Pb = dl.levels[static_cast<std::size_t>(b)].in_finest[d];
    T.block(at_a[d], at_b[d], Pa.cols(), Pb.cols()) = Pa.transpose() * Pb;
  }
  VecX qb = VecX::Zero(at_b[D]);
  if (at_b[D] > 0) {
    const MatX KT = K * T;
    const Eigen::LDLT<MatX> ldlt(T.transpose() * KT);
    if (ldlt.info() == Eigen::Success && ldlt.vectorD().minCoeff() > 0.0) qb = ldlt.solve(KT.transpose() * q);
    else qb = T.transpose() * q;  // no energy norm to speak of: the mass norm
  }
  const VecX e = q - T * qb;
  out.held += quadratic(K, e);
  for (std::size_t d = 0; d < D; ++d) out.q.push_back(qb.segment(at_b[d], at_b[d + 1] - at_b[d]));
  return out;
}

}  // namespace

LevelSwitchEnergy level_switch_energy(const Registry& registry, Entity body, int level, const Vec3& gravity) {
  // Near an equilibrium of the finer model the held energy is the jump of the total energy
  // (elastic and gravitational) to second order: the gradient there is zero.
  (void)gravity;
  const DetailLevels& dl = registry.get<DetailLevels>(body);
  const Mapped m = map_state(registry, body, dl, level);
  return {m.held, m.elastic};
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
  if (level > a && !force) {
    const LevelSwitchEnergy e = level_switch_energy(registry, body, level, gravity);
    if (e.dropped > dl->defer_share * e.elastic && e.dropped > dl->rest_floor) {
      dl->requested = level;
      return false;
    }
  }
  // The state in the new level's coordinates, taken before the layouts move.
  const std::vector<Entity> domains = registry.get<SubspaceModel>(body).domains;
  Mapped m = map_state(registry, body, *dl, level);
  std::vector<VecX>& q = m.q;
  std::vector<VecX>& qd = m.qd;
  // The stability check's history goes with the body, not with the level.
  const UnifiedSystem& was = registry.get<UnifiedSystem>(body);
  const double peak = was.peak_energy, work = was.work_done;
  park(registry, body, dl->levels[static_cast<std::size_t>(a)]);
  unpark(registry, body, dl->levels[static_cast<std::size_t>(level)]);
  UnifiedSystem& sys = registry.get<UnifiedSystem>(body);
  sys.peak_energy = peak, sys.work_done = work;
  dl->current = level;
  dl->requested = -1;
  ++dl->switches;
  for (std::size_t d = 0; d < domains.size(); ++d) {
    ReducedState& s = registry.get<ReducedState>(domains[d]);
    s.q = std::move(q[d]);
    s.qd = std::move(qd[d]);
  }
  const SubspaceModel& now = registry.get<SubspaceModel>(body);
  for (DomainRef& d : gather_domains(registry, now, *now.partition))
    compute_local_positions(now.assembly->rest_x, *d.info, *d.basis, d.reduced->q, d.forces->local_positions);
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
    else ++out.deferred, ++dl->deferred_steps;
  }
  return out;
}

}  // namespace quilt
