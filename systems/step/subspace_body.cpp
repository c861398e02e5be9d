#include "systems/step/subspace_body.hpp"

#include <algorithm>
#include <map>

#include "quilt/components/unified_system.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/unified_assembly.hpp"
#include "systems/step/unified_solve.hpp"

namespace quilt {

void make_subspace_body(Registry& registry, Entity body, const SubspaceBodyInputs& in,
                        const WorldSettings& settings) {
  SubspaceModel& model = registry.emplace<SubspaceModel>(body);
  model.assembly = in.assembly;
  model.partition = in.partition;
  model.vertex_mass = in.vertex_mass;
  model.runtime_vertex = in.runtime_vertex;
  model.body_vertex = in.body_vertex;
  model.domains = in.domains;
  model.spring_stiffness = in.spring_stiffness;
  // In domain order, each domain's vertices by local index, so the reconstruction reads every
  // domain's rows front to back (octopus_softcon_83k's 18,470 surface vertices: 0.286 against
  // 0.258 ms/step interleaved, in body order against this). Each vertex is written by itself:
  // the order changes no bits.
  model.read_vertices = in.read_vertices;
  {
    const PartitionData& p = *in.partition;
    auto key = [&](int body_vertex) {
      const int v = in.runtime_vertex.empty() ? body_vertex : in.runtime_vertex[body_vertex];
      return std::make_pair(p.domain_of_vertex[v], p.local_index[v]);
    };
    std::stable_sort(model.read_vertices.begin(), model.read_vertices.end(), [&](int a, int b) { return key(a) < key(b); });
  }
  model.inertia = settings.inertia;
  model.reconstruct = settings.reconstruct;
  model.solver = settings.reduced_solver;
  model.scheme = in.method == BodyMethod::TwoStep ? CouplingScheme::TwoStep : CouplingScheme::OneStep;
  model.newton_iterations = in.newton_iterations > 0    ? in.newton_iterations
                            : settings.newton_iterations > 0 ? settings.newton_iterations
                                                             : 1;
  const PartitionData& part = *in.partition;
  const VecX& rest = in.assembly->rest_x;

  int offset = 0;
  for (std::size_t i = 0; i < in.domains.size(); ++i) {
    const Entity de = in.domains[i];
    const DomainInfo& info = part.domains[i];
    const BasisData& basis = *registry.get<Basis>(de).data;
    const int r = static_cast<int>(basis.U.cols());
    const int nq = info.anchored ? r : r + 6;
    model.offset.push_back(offset);
    model.size.push_back(nq);
    model.modes.push_back(r);
    offset += nq;
    Eigen::Matrix<double, 3, Eigen::Dynamic> mU = Eigen::Matrix<double, 3, Eigen::Dynamic>::Zero(3, r);
    for (std::size_t k = 0; k < info.vertices.size(); ++k)
      mU += in.vertex_mass[info.vertices[k]] * basis.U.middleRows<3>(3 * k);
    model.mass_basis_sum.push_back(mU);
    model.basis_rows.emplace_back(basis.U);

    TetMesh own;
    own.rest_positions.resize(3, static_cast<Eigen::Index>(info.vertices.size()));
    for (std::size_t k = 0; k < info.vertices.size(); ++k) own.rest_positions.col(k) = rest.segment<3>(3 * info.vertices[k]);
    for (int t : info.elements) {
      std::array<int, 4> tet;
      for (int a = 0; a < 4; ++a) tet[a] = part.local_index[in.assembly->tets[t][a]];
      own.tets.push_back(tet);
    }
    model.domain_assembly.push_back(make_fem_assembly(own, in.assembly->material));

    RigidFrame& fr = registry.emplace<RigidFrame>(de);
    fr.c = info.rest_com;
    fr.anchored = info.anchored;
    ReducedState& s = registry.emplace<ReducedState>(de);
    s.q = VecX::Zero(r);
    s.qd = VecX::Zero(r);
    registry.emplace<DomainForces>(de);
  }
  model.dimension = offset;
  // A full-space domain is one big sparse block, which block Cholesky factors dense. Issue 17
  // asks for the faster of a Schur complement on that block and a sparse factorization of the
  // whole; factor + solve measured (bench scene, 2 cores; block / CHOLMOD on A's pattern / Schur):
  // the paper's beam with its 225-dof layer 0.40 / 0.58 / 0.36 ms, a 525-dof layer 3.35 / 1.58 /
  // 1.10 ms, the octopus's 1,146-dof arm layer 28.5 / 3.79 / 3.13 ms. So "auto" takes the Schur
  // complement for every body with full-space domains, block Cholesky for the others.
  int full_space_dofs = 0;
  for (std::size_t i = 0; i < part.domains.size(); ++i)
    if (part.domains[i].full_space) full_space_dofs += model.size[i];
  // A body that is full-space domains only has nothing to take a complement onto: CHOLMOD on
  // its sparse matrix.
  if (model.solver == ReducedSolver::Auto)
    model.solver = full_space_dofs == 0              ? ReducedSolver::Block
                   : full_space_dofs == model.dimension ? ReducedSolver::Cholmod
                                                        : ReducedSolver::Schur;
  // The Schur complement needs a sparse block to eliminate and a dense part to keep (and the
  // two-step scheme solves its own two systems).
  if (model.solver == ReducedSolver::Schur && full_space_dofs == model.dimension) model.solver = ReducedSolver::Cholmod;
  if (model.solver == ReducedSolver::Schur && (full_space_dofs == 0 || in.method == BodyMethod::TwoStep))
    model.solver = ReducedSolver::Block;
  // Pins exert reaction torques the correction cannot see, and the two-step baseline is kept
  // as the paper describes it (its artificial damping is what it shows).
  const bool free = std::none_of(part.domains.begin(), part.domains.end(), [](const DomainInfo& d) { return d.anchored; });
  const bool one_step = model.scheme == CouplingScheme::OneStep;
  model.full_tangent = one_step && (settings.tangent == TangentModel::Full || (settings.tangent == TangentModel::Auto && free));
  model.asymmetric = model.full_tangent;
  if (free && one_step) model.common_motion = model.full_tangent ? CommonMotion::AboutPrediction : CommonMotion::AboutStart;
  model.conserve_angular_momentum = free && one_step && settings.angular_momentum == AngularMomentum::Conserve;

  // Coupling groups: elements by the exact set of domains they touch.
  std::map<std::vector<int>, int> group_of;
  auto group_for = [&](std::vector<int> owners) -> CouplingGroup& {
    auto [it, fresh] = group_of.try_emplace(owners, static_cast<int>(model.groups.size()));
    if (fresh) {
      CouplingGroup g;
      g.owners = owners;
      for (int o : owners) {
        g.owner_offset.push_back(g.dimension);
        g.dimension += model.size[o];
      }
      model.groups.push_back(std::move(g));
    }
    return model.groups[it->second];
  };
  auto slot_of = [](const CouplingGroup& g, int domain) {
    return static_cast<int>(std::lower_bound(g.owners.begin(), g.owners.end(), domain) - g.owners.begin());
  };
  for (int t : part.coupling_elements) {
    std::vector<int> owners;
    for (int v : in.assembly->tets[t]) owners.push_back(part.domain_of_vertex[v]);
    std::sort(owners.begin(), owners.end());
    owners.erase(std::unique(owners.begin(), owners.end()), owners.end());
    group_for(owners).elements.push_back(t);
  }
  for (CouplingGroup& g : model.groups) {
    if (g.elements.empty()) continue;
    std::map<int, int> index;  // runtime vertex → group vertex
    TetMesh mesh;
    for (int t : g.elements) {
      std::array<int, 4> tet;
      for (int a = 0; a < 4; ++a) {
        const int v = in.assembly->tets[t][a];
        auto [it, fresh] = index.try_emplace(v, static_cast<int>(g.vertex_slot.size()));
        if (fresh) {
          g.vertex_slot.push_back(slot_of(g, part.domain_of_vertex[v]));
          g.vertex_local.push_back(part.local_index[v]);
        }
        tet[a] = it->second;
      }
      mesh.tets.push_back(tet);
    }
    mesh.rest_positions.resize(3, static_cast<Eigen::Index>(index.size()));
    for (const auto& [v, i] : index) mesh.rest_positions.col(i) = rest.segment<3>(3 * v);
    g.assembly = make_fem_assembly(mesh, in.assembly->material);
  }
  for (const auto& [va, vb] : in.spring_pairs) {
    const int da = part.domain_of_vertex[va], db = part.domain_of_vertex[vb];
    std::vector<int> owners = {std::min(da, db), std::max(da, db)};
    CouplingGroup& g = group_for(owners);
    g.springs.push_back({slot_of(g, da), part.local_index[va], slot_of(g, db), part.local_index[vb]});
  }

  UnifiedSystem& sys = registry.emplace<UnifiedSystem>(body);
  init_unified_system(model, sys);
  init_coupling_terms(model, sys);
  analyze_unified_system(model, sys);
  auto domains = gather_domains(registry, model, part);
  const FullAccess owner(registry);
  init_domain_forces(model, domains, owner.key<DomainForces>());
  for (DomainRef& d : domains)
    compute_local_positions(rest, *d.info, *d.basis, d.reduced->q, d.forces_for(owner.key<DomainForces>()).local_positions);
}

void project_state_to_domains(Registry& registry, Entity body, const VecX& x, const VecX& v) {
  const SubspaceModel& model = registry.get<SubspaceModel>(body);
  const PartitionData& part = *model.partition;
  const VecX& rest = model.assembly->rest_x;
  const VecX& m = model.vertex_mass;
  // Runtime vertex → body vertex whose state it takes (springs: every copy takes its original's).
  const int n_runtime = static_cast<int>(part.domain_of_vertex.size());
  std::vector<int> source(n_runtime);
  for (int k = 0; k < n_runtime; ++k) source[k] = model.body_vertex.empty() ? k : model.body_vertex[k];
  auto domains = gather_domains(registry, model, part);
  for (std::size_t i = 0; i < domains.size(); ++i) {
    DomainRef& d = domains[i];
    const DomainInfo& info = *d.info;
    const int n = static_cast<int>(info.vertices.size());
    const auto X = [&](int k) { return x.segment<3>(3 * source[info.vertices[k]]); };
    const auto V = [&](int k) { return v.segment<3>(3 * source[info.vertices[k]]); };
    RigidFrame& fr = d.frame_for(FullAccess(registry).key<RigidFrame>());
    ReducedState& s = d.reduced_for(FullAccess(registry).key<ReducedState>());
    if (!info.anchored) {
      Vec3 c = Vec3::Zero(), vc = Vec3::Zero();
      for (int k = 0; k < n; ++k) {
        c += m[info.vertices[k]] * X(k);
        vc += m[info.vertices[k]] * V(k);
      }
      c /= info.mass;
      vc /= info.mass;
      Mat3 A = Mat3::Zero();
      for (int k = 0; k < n; ++k)
        A += m[info.vertices[k]] * (X(k) - c) * rest_local(rest, info, info.vertices[k]).transpose();
      fr.c = c;
      fr.v = vc;
      fr.R = nearest_rotation(A);
    }
    // q = Uᵀ M (Rᵀ(x − c) − X̂).
    VecX u(3 * n);
    for (int k = 0; k < n; ++k)
      u.segment<3>(3 * k) = m[info.vertices[k]] * (fr.R.transpose() * (X(k) - fr.c) - rest_local(rest, info, info.vertices[k]));
    s.q = d.basis->U.transpose() * u;
    if (!info.anchored) {
      // ω = I⁻¹ L about c with the deformed inertia of the current shape.
      Vec3 L = Vec3::Zero();
      Mat3 I = Mat3::Zero();
      for (int k = 0; k < n; ++k) {
        const double mk = m[info.vertices[k]];
        const Vec3 rk = X(k) - fr.c;
        L += mk * rk.cross(V(k) - fr.v);
        I += mk * (rk.squaredNorm() * Mat3::Identity() - rk * rk.transpose());
      }
      fr.w = I.ldlt().solve(L);
    }
    for (int k = 0; k < n; ++k) {
      const Vec3 rk = X(k) - fr.c;
      u.segment<3>(3 * k) = m[info.vertices[k]] * (fr.R.transpose() * (V(k) - fr.v - fr.w.cross(rk)));
    }
    s.qd = d.basis->U.transpose() * u;
    fr.w_local_prev = fr.R.transpose() * fr.w;
  }
}

}  // namespace quilt
