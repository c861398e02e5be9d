// Cubature (An et al. 2008) for domain and interface forces: exactness with every element at
// weight 1, held-out error against the sample count, momentum with interface cubature,
// determinism, and trajectory error against the exact evaluation.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "quilt/components/domain_forces.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "systems/bake/cubature_bake.hpp"
#include "systems/step/coupling_forces.hpp"
#include "systems/step/cubature_evaluation.hpp"
#include "systems/step/domain_elasticity.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "systems/step/fixed_modes.hpp"
#include "systems/step/momentum_correction.hpp"
#include "systems/step/unified_assembly.hpp"
#include "quilt/components/step_forces.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

test::BeamSpec small_beam() {
  test::BeamSpec b = test::default_beam();
  b.cells = {10, 2, 2};
  b.modes = 12;
  b.cuts = {0.5};
  return b;
}

std::unique_ptr<World> make(const test::BeamSpec& spec) {
  std::string err;
  auto w = test::make_world(test::make_beam_scene(spec), &err);
  EXPECT_TRUE(w) << err;
  return w;
}

// A group's terms from its assembled sparse K and the dense velocity map G of every group
// vertex: Gᵀf, GᵀKG and the full tangent's geometric terms. The coupling stage evaluated exact
// groups this way before its rule kernels took them over (with every element at weight one);
// kept here as the independent reference those kernels are checked against.
struct GroupReference {
  VecX force;
  MatX stiffness, geometric;
};
GroupReference assembled_group_terms(const SubspaceModel& model, const CouplingGroup& grp,
                                     const std::vector<DomainRef>& domains) {
  const int n = grp.assembly->vertex_count;
  CouplingTerms c;
  c.positions.setZero(3 * n);
  c.G.setZero(3 * n, grp.dimension);
  fill_group_kinematics(grp, domains, c);
  VecX f(3 * n);
  SparseMat K = grp.assembly->pattern;
  compute_forces_and_stiffness(*grp.assembly, c.positions, f, K, false);
  GroupReference ref;
  ref.force = c.G.transpose() * f;
  const MatX KG = K * c.G;
  ref.stiffness = c.G.transpose() * KG;
  if (model.full_tangent) {
    ref.geometric.setZero(grp.dimension, grp.dimension);
    for (int i = 0; i < n; ++i) {
      const int slot = grp.vertex_slot[i], k = grp.vertex_local[i];
      const DomainRef& d = domains[grp.owners[slot]];
      const int o = grp.owner_offset[slot];
      add_geometric_stiffness(d, k, d.forces->local_positions.segment<3>(3 * k), f.segment<3>(3 * i),
                              ref.geometric.block(o, o, d.nq, d.nq));
    }
  }
  return ref;
}

// Every element at weight 1 must reproduce the exact evaluation (forces, stiffness and, on a
// free body, the full tangent's geometric terms): the rule paths (the domain rule's U_e
// products, the uniform interface rule's blocked G_e products) against the assembled ones,
// both as the exact evaluation runs them (the groups' whole rules) and as weight-one rules.
double weight_one_difference(World& w) {
  Registry& reg = w.registry();
  SubspaceModel& model = reg.get<SubspaceModel>(w.entity(0));
  UnifiedSystem& sys = reg.get<UnifiedSystem>(w.entity(0));
  auto domains = gather_domains(reg, model, *model.partition);
  evaluate_domain_elasticity(model, domains, true, false, FullAccess(reg).key<DomainForces>());
  evaluate_coupling(model, domains, true, false, sys);
  std::vector<VecX> f;
  std::vector<MatX> K;
  for (const auto& d : domains) f.push_back(d.forces->internal), K.push_back(d.forces->stiffness);
  std::vector<VecX> cf;
  std::vector<MatX> cK, cJ;
  for (const auto& g : model.groups) {
    const GroupReference ref = assembled_group_terms(model, g, domains);
    cf.push_back(ref.force), cK.push_back(ref.stiffness), cJ.push_back(ref.geometric);
  }
  double worst = 0.0;
  auto compare_groups = [&] {
    for (std::size_t g = 0; g < sys.coupling.size(); ++g) {
      worst = std::max(worst, (sys.coupling[g].force - cf[g]).norm() / cf[g].norm());
      worst = std::max(worst, (full_group_stiffness(sys.coupling[g], model.groups[g], domains) - cK[g]).norm() / cK[g].norm());
      if (cJ[g].size() > 0) worst = std::max(worst, (sys.coupling[g].geometric - cJ[g]).norm() / cJ[g].norm());
    }
  };
  compare_groups();  // the exact evaluation

  auto all = std::make_shared<CubatureData>();
  for (std::size_t d = 0; d < domains.size(); ++d) {
    ElementRule r;
    for (std::size_t e = 0; e < domains[d].info->elements.size(); ++e) r.elements.push_back(static_cast<int>(e));
    r.weights = VecX::Ones(static_cast<Eigen::Index>(r.elements.size()));
    all->domain.push_back(r);
  }
  for (const auto& g : model.groups) {
    ElementRule r;
    for (std::size_t e = 0; e < g.elements.size(); ++e) r.elements.push_back(static_cast<int>(e));
    r.weights = VecX::Ones(static_cast<Eigen::Index>(r.elements.size()));
    all->group.push_back(r);
  }
  model.cubature = all;
  evaluate_domain_elasticity(model, domains, true, false, FullAccess(reg).key<DomainForces>());
  evaluate_coupling(model, domains, true, false, sys);
  for (std::size_t d = 0; d < domains.size(); ++d) {
    worst = std::max(worst, (domains[d].forces->internal - f[d]).norm() / f[d].norm());
    worst = std::max(worst, (domains[d].forces->stiffness - K[d]).norm() / K[d].norm());
  }
  compare_groups();  // the weight-one rules
  return worst;
}

// The unified matrix and force with the groups' projections deferred to the assembly
// (CouplingTerms::deferred: each block of the matrix summed from every group's vertex pairs by
// one task) against the groups' own blocks scattered (the path weight_one_difference checks):
// the largest relative difference; `deferred` tells whether any group took the deferred path.
double deferred_assembly_difference(World& w, bool& deferred) {
  Registry& reg = w.registry();
  const SubspaceModel& model = reg.get<SubspaceModel>(w.entity(0));
  UnifiedSystem& sys = reg.get<UnifiedSystem>(w.entity(0));
  auto domains = gather_domains(reg, model, *model.partition);
  evaluate_domain_elasticity(model, domains, true, false, FullAccess(reg).key<DomainForces>());
  const StepForces none;
  const Vec3 g(0.0, 0.0, -9.81);
  evaluate_coupling(model, domains, true, false, sys);
  assemble_force_and_stiffness(model, domains, none, g, true, sys);
  const MatX K = sys.stiffness;
  const VecX F = sys.force;
  evaluate_coupling(model, domains, true, false, sys, {}, true);
  deferred = false;
  for (const CouplingTerms& c : sys.coupling) deferred = deferred || c.deferred;
  assemble_force_and_stiffness(model, domains, none, g, true, sys);
  return std::max((sys.stiffness - K).norm() / K.norm(), (sys.force - F).norm() / F.norm());
}

// r = 12 takes the coupling kernel's dynamic-size path and the domain kernel at 15 (16 rows)
// with zero rows, r = 7 both of those at 10, r = 29 at 30 (32 rows), r = 10 their fixed-size
// ones, r = 15 and 30 the fixed ones with their columns padded to 16 and 32 rows (padded_modes).
TEST(Cubature, EveryElementAtWeightOneIsExact) {
  for (int modes : {12, 7, 10, 15, 29, 30}) {
    test::BeamSpec b = small_beam();
    b.modes = modes;
    auto w = make(b);
    ASSERT_TRUE(w);
    for (int r : w->registry().get<SubspaceModel>(w->entity(0)).modes) ASSERT_EQ(r, modes);  // the path meant
    for (int s = 0; s < 15; ++s) ASSERT_TRUE(w->step().ok());  // a bent, moving state
    const double worst = weight_one_difference(*w);
    std::printf("r = %d, all elements at weight 1: largest relative difference from the exact terms %.2e\n", modes, worst);
    EXPECT_LT(worst, 1e-12);
    bool deferred = false;
    const double assembled = deferred_assembly_difference(*w, deferred);
    std::printf("r = %d, projections deferred to the assembly: relative difference %.2e\n", modes, assembled);
    EXPECT_EQ(deferred, with_fixed_modes(modes, [](auto) {}));  // at the compiled r only
    EXPECT_LT(assembled, 1e-13);
  }
}

// The same on a free, spinning body whose four domains meet along an edge (groups of two,
// three and four owners, every owner free, the full tangent on).
TEST(Cubature, EveryElementAtWeightOneIsExactWithFourFreeDomainsMeetingAtAnEdge) {
  for (int modes : {12, 10, 30}) {
  test::BeamSpec b = small_beam();
  b.modes = modes;
  b.cells = {10, 4, 4};
  b.clamped = false;
  b.gravity = Vec3::Zero();
  SceneDesc scene = test::make_beam_scene(b);
  scene.bodies[0].partition.planes.push_back(Eigen::Vector4d(0.0, 1.0, 0.0, 0.051));
  std::string err;
  auto w = test::make_world(scene, &err);
  ASSERT_TRUE(w) << err;
  const SubspaceModel& model = w->registry().get<SubspaceModel>(w->entity(0));
  ASSERT_EQ(model.domains.size(), 4u);
  for (int r : model.modes) ASSERT_EQ(r, modes);
  ASSERT_TRUE(model.full_tangent);
  std::size_t widest = 0;
  for (const auto& g : model.groups) widest = std::max(widest, g.owners.size());
  EXPECT_GE(widest, 3u);
  const Mat3X X0 = w->positions(0);
  const int n = w->vertex_count(0);
  VecX x(3 * n), v(3 * n);
  for (int k = 0; k < n; ++k) {
    Vec3 p = X0.col(k);
    p.z() += 0.06 * (p.x() - 0.5) * (p.x() - 0.5);
    x.segment<3>(3 * k) = p;
    v.segment<3>(3 * k) = Vec3(0.0, 0.5, 3.0).cross(p - Vec3(0.5, 0.05, 0.05));
  }
  ASSERT_TRUE(w->set_state(0, x, v));
  for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
  bool deferred = false;
  const double assembled = deferred_assembly_difference(*w, deferred);
  std::printf("r = %d, four free domains, projections deferred to the assembly: relative difference %.2e\n", modes,
              assembled);
  EXPECT_EQ(deferred, with_fixed_modes(modes, [](auto) {}));
  EXPECT_LT(assembled, 1e-13);
  const double worst = weight_one_difference(*w);
  std::printf("r = %d, four free domains, all elements at weight 1: largest relative difference %.2e\n", modes, worst);
  EXPECT_LT(worst, 1e-12);
  }
}

// With the exact linear part (the default), a domain rule integrates only f(q) + K₀q: at rest its
// stiffness is the exact reduced rest stiffness, and at a small q its force is −K₀q up to O(|q|²),
// however few elements the rule has. A rule that integrates the linear part itself (linear =
// "rule", the paper's) is off there by its own training error.
TEST(Cubature, ExactLinearPartIsExactAtSmallDeformation) {
  // [linear][0: at rest, 1: |q| ~ 1e-5, 2: |q| ~ 1e-6]
  double worst[2][3] = {{0, 0, 0}, {0, 0, 0}};
  for (int linear = 0; linear < 2; ++linear) {
    auto w = make(small_beam());
    ASSERT_TRUE(w);
    Registry& reg = w->registry();
    const Entity body = w->entity(0);
    CubatureSettingsDesc s;
    s.domain = DomainCubature::Optimized;
    s.samples = 6;  // a crude rule: far from the exact integral
    s.tolerance = 0.0;
    s.training_poses = 20;
    s.linear = linear == 0 ? CubatureLinearPart::Exact : CubatureLinearPart::Rule;
    auto cub = bake_cubature(reg, body, s);
    ASSERT_TRUE(cub.ok()) << cub.error().to_string();
    SubspaceModel& model = reg.get<SubspaceModel>(body);
    auto domains = gather_domains(reg, model, *model.partition);
    const auto key = FullAccess(reg).key<DomainForces>();
    for (std::size_t d = 0; d < domains.size(); ++d) {
      ASSERT_EQ(cub->domain[d].elements.size(), 6u);
      EXPECT_EQ(cub->domain[d].linear_correction.rows(), linear == 0 ? domains[d].r : 0);
    }
    const double eps[3] = {0.0, 1e-5, 1e-6};
    for (int k = 0; k < 3; ++k) {
      // q = eps along a fixed mix of the modes (each mode's scale is its M-norm, about 1).
      for (std::size_t d = 0; d < domains.size(); ++d) {
        VecX& q = domains[d].reduced_for(FullAccess(reg).key<ReducedState>()).q;
        for (Eigen::Index j = 0; j < q.size(); ++j) q[j] = eps[k] * std::cos(1.0 + 0.7 * j + d);
      }
      model.cubature = nullptr;
      evaluate_domain_elasticity(model, domains, true, false, key);
      std::vector<VecX> f;
      std::vector<MatX> K;
      for (const auto& d : domains) f.push_back(d.forces->internal), K.push_back(d.forces->stiffness);
      model.cubature = std::make_shared<const CubatureData>(cub.value());
      evaluate_domain_elasticity(model, domains, true, false, key);
      for (std::size_t d = 0; d < domains.size(); ++d)
        worst[linear][k] = std::max(worst[linear][k], k == 0 ? (domains[d].forces->stiffness - K[d]).norm() / K[d].norm()
                                                             : (domains[d].forces->internal - f[d]).norm() / f[d].norm());
    }
  }
  std::printf("6-element domain rules, exact linear part / the rule's own: stiffness at rest off by %.2e / %.2e; "
              "force at |q| ~ 1e-5 off by %.2e / %.2e, at 1e-6 by %.2e / %.2e\n",
              worst[0][0], worst[1][0], worst[0][1], worst[1][1], worst[0][2], worst[1][2]);
  EXPECT_LT(worst[0][0], 1e-12);
  // The remainder is O(|q|²): its relative share falls with |q| (×10 here), the rule's own does not.
  EXPECT_GT(worst[0][1] / worst[0][2], 5.0);
  EXPECT_LT(worst[0][1] / worst[0][2], 20.0);
  EXPECT_LT(worst[0][2], 1e-4);
  EXPECT_GT(worst[1][0], 1e-2);  // the checks above can fail
  EXPECT_GT(worst[1][2], 1e-2);
}

// The automatic least sizes (CubatureSettingsDesc::min_samples): a domain rule keeps at least 3r
// elements; an interface of fewer than 2 Σ nq elements keeps all of them at weight one (exact);
// min_samples = 0 leaves both to the tolerance (the paper's).
TEST(Cubature, AutomaticLeastRuleSizes) {
  auto w = make(small_beam());
  ASSERT_TRUE(w);
  Registry& reg = w->registry();
  const Entity body = w->entity(0);
  const SubspaceModel& model = reg.get<SubspaceModel>(body);
  ASSERT_EQ(model.groups.size(), 1u);
  const auto& grp = model.groups[0];
  ASSERT_LT(grp.elements.size(), 2u * grp.dimension) << "the small beam's interface is small";
  CubatureSettingsDesc s;
  s.domain = DomainCubature::Optimized;
  s.interface = InterfaceCubature::Uniform;
  s.tolerance = 0.1;  // met early: the least sizes bind
  s.training_poses = 20;
  auto automatic = bake_cubature(reg, body, s);
  ASSERT_TRUE(automatic.ok()) << automatic.error().to_string();
  s.min_samples = 0;
  auto none = bake_cubature(reg, body, s);
  ASSERT_TRUE(none.ok()) << none.error().to_string();
  for (std::size_t d = 0; d < automatic->domain.size(); ++d) {
    const std::size_t own = model.domain_assembly[d]->tets.size();
    EXPECT_EQ(automatic->domain[d].elements.size(), std::min<std::size_t>(own, 3 * model.modes[d]));
    EXPECT_LT(none->domain[d].elements.size(), automatic->domain[d].elements.size());
  }
  EXPECT_EQ(automatic->group[0].elements.size(), grp.elements.size());
  EXPECT_EQ(automatic->group[0].weights, VecX::Ones(static_cast<Eigen::Index>(grp.elements.size())));
  EXPECT_LT(none->group[0].elements.size(), grp.elements.size());
}

// The training states are kept between calls (a sweep trains once); what they depend on must
// be in the key: another partition, seed or count computed after a kept one equals its cold
// computation, and the kept states give the same poses as computing them afresh.
TEST(Cubature, KeptTrainingStatesAreKeyedByPartitionSeedAndCount) {
  test::BeamSpec other = small_beam();
  other.cuts = {0.3};
  auto a = make(small_beam());
  auto b = make(other);
  ASSERT_TRUE(a && b);
  auto poses = [](World& w, int count, int seed) {
    return sample_training_poses(w.registry(), w.entity(0), count, seed);
  };
  auto same = [](const std::vector<TrainingPose>& x, const std::vector<TrainingPose>& y) {
    if (x.size() != y.size()) return false;
    for (std::size_t p = 0; p < x.size(); ++p)
      for (std::size_t d = 0; d < x[p].q.size(); ++d)
        if (x[p].q[d] != y[p].q[d] || x[p].c[d] != y[p].c[d]) return false;
    return true;
  };
  clear_training_state_memo();
  const auto b_cold = poses(*b, 6, 1), b_seed2_cold = poses(*b, 6, 2), b_count5_cold = poses(*b, 5, 1);
  clear_training_state_memo();
  const auto a_cold = poses(*a, 6, 1);
  EXPECT_TRUE(same(poses(*a, 6, 1), a_cold)) << "kept states give the cold poses";
  EXPECT_TRUE(same(poses(*b, 6, 1), b_cold)) << "another partition is not served a's states";
  EXPECT_TRUE(same(poses(*b, 6, 2), b_seed2_cold)) << "another seed";
  EXPECT_TRUE(same(poses(*b, 5, 1), b_count5_cold)) << "another count";
  EXPECT_FALSE(same(b_cold, b_seed2_cold)) << "the seeds do give different poses";
}

TEST(Cubature, HeldOutErrorFallsWithSampleCountAndSeedsRepeat) {
  auto w = make(small_beam());
  ASSERT_TRUE(w);
  Registry& reg = w->registry();
  const Entity body = w->entity(0);
  const auto held_out = sample_training_poses(reg, body, 15, 99);
  std::vector<double> dom_err, grp_err;
  CubatureData first;
  for (int samples : {4, 16, 64}) {
    CubatureSettingsDesc s;
    s.domain = DomainCubature::Optimized;
    s.interface = InterfaceCubature::Uniform;
    s.samples = samples;
    s.tolerance = 0.0;
    s.training_poses = 20;
    s.min_samples = 0;  // the budget alone decides (the small beam's interface would be kept whole)
    auto cub = bake_cubature(reg, body, s);
    ASSERT_TRUE(cub.ok()) << cub.error().to_string();
    double de = 0, ge = 0;
    for (std::size_t d = 0; d < cub->domain.size(); ++d) de = std::max(de, domain_rule_error(reg, body, static_cast<int>(d), cub->domain[d], held_out));
    for (std::size_t g = 0; g < cub->group.size(); ++g) ge = std::max(ge, group_rule_error(reg, body, static_cast<int>(g), cub->group[g], held_out));
    dom_err.push_back(de);
    grp_err.push_back(ge);
    // Non-uniform weights on the same samples: never worse on the training poses (the uniform
    // weights are feasible for every component's NNLS); on held-out poses, reported.
    s.interface = InterfaceCubature::Nonuniform;
    auto non = bake_cubature(reg, body, s);
    ASSERT_TRUE(non.ok()) << non.error().to_string();
    const auto training = sample_training_poses(reg, body, s.training_poses, s.seed);
    double nu_held = 0, nu_train = 0, u_train = 0;
    for (std::size_t g = 0; g < non->group.size(); ++g) {
      EXPECT_EQ(non->group[g].elements, cub->group[g].elements);
      nu_held = std::max(nu_held, group_rule_error(reg, body, static_cast<int>(g), non->group[g], held_out));
      nu_train = std::max(nu_train, group_rule_error(reg, body, static_cast<int>(g), non->group[g], training));
      u_train = std::max(u_train, group_rule_error(reg, body, static_cast<int>(g), cub->group[g], training));
    }
    EXPECT_LE(nu_train, u_train + 1e-12);
    std::printf("%2d samples: held-out relative error, worst domain %.4f, worst interface uniform %.4f / non-uniform %.4f"
                " (training: %.4f / %.4f; bake %.1f s training, %.1f s optimization)\n",
                samples, de, ge, nu_held, u_train, nu_train, cub->training_seconds, cub->optimization_seconds);
    if (samples == 16) {
      auto again = bake_cubature(reg, body, s);
      ASSERT_TRUE(again.ok());
      for (std::size_t d = 0; d < cub->domain.size(); ++d) {
        EXPECT_EQ(again->domain[d].elements, cub->domain[d].elements);
        EXPECT_EQ(again->domain[d].weights, cub->domain[d].weights);
      }
    }
  }
  EXPECT_LT(dom_err[1], dom_err[0]);
  EXPECT_LT(dom_err[2], dom_err[1]);
  EXPECT_LT(grp_err[2], grp_err[0]);
}

TEST(Cubature, InterfaceCubatureConservesLinearMomentum) {
  test::BeamSpec b = small_beam();
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.dt = 0.01;
  double L_drift[3] = {0, 0, 0};
  for (int use : {0, 1, 2}) {
    SceneDesc scene = test::make_beam_scene(b);
    if (use) {
      scene.bodies[0].cubature.domain = DomainCubature::Optimized;
      scene.bodies[0].cubature.interface = use == 1 ? InterfaceCubature::Uniform : InterfaceCubature::Nonuniform;
      scene.bodies[0].cubature.samples = 12;
      scene.bodies[0].cubature.training_poses = 20;
    }
    std::string err;
    auto w = test::make_world(scene, &err);
    ASSERT_TRUE(w) << err;
    const int n = w->vertex_count(0);
    const Mat3X X0 = w->positions(0);
    VecX x = Eigen::Map<const VecX>(X0.data(), 3 * n), v(3 * n);
    for (int k = 0; k < n; ++k) {
      x[3 * k + 2] += 0.05 * (X0(0, k) - 0.5) * (X0(0, k) - 0.5);
      v.segment<3>(3 * k) = Vec3(0.2, 0.0, 0.1) + Vec3(0.0, 0.5, 2.0).cross(X0.col(k) - Vec3(0.5, 0.05, 0.05));
    }
    ASSERT_TRUE(w->set_state(0, x, v));
    const Vec3 p0 = test::linear_momentum(*w), L0 = test::angular_momentum(*w);
    double p_drift = 0;
    for (int s = 0; s < 100; ++s) {
      ASSERT_TRUE(w->step().ok());
      p_drift = std::max(p_drift, (test::linear_momentum(*w) - p0).norm() / p0.norm());
    }
    L_drift[use] = (test::angular_momentum(*w) - L0).norm() / L0.norm();
    std::printf("%s: linear momentum drift %.2e, angular momentum change over 1 s %.3f\n",
                use == 0 ? "exact" : use == 1 ? "cubature (domain + uniform interface)" : "cubature (domain + non-uniform interface, LU)",
                p_drift, L_drift[use]);
    EXPECT_LT(p_drift, 1e-10);
  }
  EXPECT_LT(L_drift[1], 1.5 * L_drift[0] + 0.01);
}

// A free, weightless small beam cut at `cuts` whose interfaces use the given rule (12
// samples from 20 training poses).
std::unique_ptr<World> free_beam_with_interface_rule(InterfaceCubature ic, std::vector<double> cuts, std::string* err) {
  test::BeamSpec b = small_beam();
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.cuts = std::move(cuts);
  SceneDesc scene = test::make_beam_scene(b);
  scene.bodies[0].cubature.interface = ic;
  scene.bodies[0].cubature.samples = 12;
  scene.bodies[0].cubature.training_poses = 20;
  return test::make_world(scene, err);
}

// The coupling forces are internal: their torque about any point vanishes, with each element's
// weights shared by every rigid row (f and τ of all its owners). Checked on a bent, turned and
// stretched state, for the uniform rule and the non-uniform one (whose separate f and τ sets
// left a torque error (w_f − w_τ)(cᵢ − cⱼ) × fᵢ per element before).
TEST(Cubature, InterfaceRulesExertNoNetTorque) {
  for (InterfaceCubature ic : {InterfaceCubature::Exact, InterfaceCubature::Uniform, InterfaceCubature::Nonuniform}) {
    std::string err;
    auto w = free_beam_with_interface_rule(ic, {0.35, 0.7}, &err);
    ASSERT_TRUE(w) << err;
    const Mat3X X0 = w->positions(0);
    const int n = static_cast<int>(X0.cols());
    const Mat3 R = rotation_exp(Vec3(0.3, -0.5, 0.8));
    VecX x(3 * n), v = VecX::Zero(3 * n);
    for (int k = 0; k < n; ++k) {
      Vec3 p = X0.col(k);
      p.z() += 0.08 * (p.x() - 0.5) * (p.x() - 0.5);
      p.x() *= 1.01;
      x.segment<3>(3 * k) = R * p;
    }
    ASSERT_TRUE(w->set_state(0, x, v));
    Registry& reg = w->registry();
    const Entity e = w->entity(0);
    SubspaceModel& model = reg.get<SubspaceModel>(e);
    UnifiedSystem& sys = reg.get<UnifiedSystem>(e);
    std::vector<DomainRef> domains;
    gather_domains(reg, model, *model.partition, domains);
    evaluate_domain_elasticity(model, domains, true, false, FullAccess(reg).key<DomainForces>());
    evaluate_coupling(model, domains, true, false, sys);
    sys.newton_iterations = 0;
    assemble_force_and_stiffness(model, domains, reg.get<StepForces>(e), Vec3::Zero(), true, sys);
    const VecX F = sys.force - sys.external - sys.explicit_force;
    const Vec3 c = domains_centre_of_mass(domains);
    Vec3 net = Vec3::Zero();
    double scale = 0.0;
    for (const DomainRef& d : domains) {
      net += F.segment<3>(d.offset + d.r);
      scale += F.segment<3>(d.offset + d.r + 3).norm() + (d.frame->c - c).cross(F.segment<3>(d.offset + d.r)).norm();
    }
    const double torque = generalized_torque(domains, F, c).norm();
    std::printf("%s interface: net coupling force %.2e N, net torque %.2e N·m (of Σ|τ| %.3g N·m)\n",
                ic == InterfaceCubature::Exact ? "exact" : ic == InterfaceCubature::Uniform ? "uniform" : "non-uniform", net.norm(),
                torque, scale);
    ASSERT_GT(scale, 1e-3);
    EXPECT_LT(torque, 1e-10 * scale);
    EXPECT_LT(net.norm(), 1e-10 * scale);
  }
}

// A rule left empty by the bake (an interface whose training forces were all zero) must not
// switch the coupling off: the group falls back to exact evaluation.
TEST(Cubature, EmptyInterfaceRuleFallsBackToExactEvaluation) {
  std::string err;
  auto w = free_beam_with_interface_rule(InterfaceCubature::Uniform, small_beam().cuts, &err);
  ASSERT_TRUE(w) << err;
  const Mat3X X0 = w->positions(0);
  const int n = static_cast<int>(X0.cols());
  VecX x(3 * n), v = VecX::Zero(3 * n);
  for (int k = 0; k < n; ++k) x.segment<3>(3 * k) = Vec3(1.02 * X0(0, k), X0(1, k), X0(2, k) + 0.05 * X0(0, k) * X0(0, k));
  ASSERT_TRUE(w->set_state(0, x, v));
  Registry& reg = w->registry();
  const Entity e = w->entity(0);
  SubspaceModel& model = reg.get<SubspaceModel>(e);
  UnifiedSystem& sys = reg.get<UnifiedSystem>(e);
  std::vector<DomainRef> domains;
  gather_domains(reg, model, *model.partition, domains);
  evaluate_domain_elasticity(model, domains, false, false, FullAccess(reg).key<DomainForces>());
  auto coupling_force = [&] {
    evaluate_coupling(model, domains, false, false, sys);
    return sys.coupling[0].force;
  };
  CubatureData emptied = *model.cubature;
  ASSERT_FALSE(emptied.group.empty());
  for (ElementRule& r : emptied.group) r = ElementRule{};
  const auto kept = model.cubature;
  model.cubature = std::make_shared<const CubatureData>(emptied);
  const VecX with_empty = coupling_force();
  model.cubature = nullptr;
  const VecX exact = coupling_force();
  model.cubature = kept;
  std::printf("empty interface rule: coupling force %.4e (exact %.4e), difference %.1e\n", with_empty.norm(), exact.norm(),
              (with_empty - exact).norm());
  ASSERT_GT(exact.norm(), 1.0);
  EXPECT_LT((with_empty - exact).norm(), 1e-12 * exact.norm());
}

TEST(Cubature, TrajectoryErrorAgainstExactEvaluation) {
  test::BeamSpec b = test::default_beam();  // 20×4×4, the paper's beam
  b.settings.reconstruct = ReconstructMode::Probes;
  SceneDesc exact_scene = test::make_beam_scene(b), cub_scene = exact_scene;
  cub_scene.bodies[0].cubature.domain = DomainCubature::Optimized;
  cub_scene.bodies[0].cubature.interface = InterfaceCubature::Uniform;
  cub_scene.bodies[0].cubature.samples = 120;
  cub_scene.bodies[0].cubature.tolerance = 0.01;
  SceneDesc cub_full_scene = cub_scene;
  cub_full_scene.bodies[0].cubature.training = TrainingSource::FullSpace;
  SceneDesc cub_force_scene = cub_scene;  // the rules fitted in the force norm (An et al.)
  cub_force_scene.bodies[0].cubature.fit = CubatureFit::Force;
  SceneDesc cub_rule_scene = cub_scene;  // the rules integrate the linear part too (the paper's)
  cub_rule_scene.bodies[0].cubature.linear = CubatureLinearPart::Rule;
  cub_rule_scene.bodies[0].cubature.min_samples = 0;
  test::BeamSpec f = b;
  f.method = BodyMethod::Full;
  f.settings.newton_tolerance = 1e-9;
  SceneDesc full_scene = test::make_beam_scene(f);
  std::vector<std::vector<Vec3>> tips(6);
  const SceneDesc* scenes[6] = {&full_scene, &exact_scene, &cub_scene, &cub_full_scene, &cub_force_scene, &cub_rule_scene};
  for (int i = 0; i < 6; ++i) {
    std::string err;
    auto w = test::make_world(*scenes[i], &err);
    ASSERT_TRUE(w) << err;
    tips[i].push_back(w->probe_samples()[0].position);
    for (int s = 0; s < 180; ++s) {
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << st.message;
      tips[i].push_back(w->probe_samples()[0].position);
    }
  }
  double peak = 0, e_exact = 0, e_cub = 0, e_cub_full = 0, e_cub_force = 0, e_cub_rule = 0;
  for (std::size_t k = 0; k < tips[0].size(); ++k) {
    peak = std::max(peak, (tips[0][k] - tips[0][0]).norm());
    e_exact = std::max(e_exact, (tips[1][k] - tips[0][k]).norm());
    e_cub = std::max(e_cub, (tips[2][k] - tips[0][k]).norm());
    e_cub_full = std::max(e_cub_full, (tips[3][k] - tips[0][k]).norm());
    e_cub_force = std::max(e_cub_force, (tips[4][k] - tips[0][k]).norm());
    e_cub_rule = std::max(e_cub_rule, (tips[5][k] - tips[0][k]).norm());
  }
  std::printf("paper's beam, 2 s: tip error against full space, exact evaluation %.3f%%, cubature %.3f%% "
              "(trained in full space: %.3f%%; fitted in the force norm: %.3f%%; the linear part in the rule, "
              "no least size: %.3f%%) of the peak\n",
              100 * e_exact / peak, 100 * e_cub / peak, 100 * e_cub_full / peak, 100 * e_cub_force / peak,
              100 * e_cub_rule / peak);
  // The energy norm (the default fit) against the force norm, both trained on the reduced model:
  // measured 0.494% against 1.68% (with the linear part in the rule: 1.02% against 2.0%).
  EXPECT_LT(e_cub, e_cub_force);
  // The exact linear part and the least rule sizes (the defaults) against the paper's rules:
  // measured 0.494% against 1.02%.
  EXPECT_LT(e_cub, e_cub_rule);
  // Issue 18's bound: cubature adds at most 20% to the exact-force error (measured: +2.1%
  // trained on the reduced model, +0.4% in full space).
  EXPECT_LT(e_cub, 1.2 * e_exact);
  EXPECT_LT(e_cub_full, 1.2 * e_exact);
}

// Issue 18's safety check on a mesh nothing was tuned on: an unstructured TetGen bar (1,180
// vertices, three plane domains × 20 modes, clamped, under gravity for 1.5 s) with the default
// cubature against the same model with exact forces, both against full space, as the RMS
// vertex error over the run (the pareto's measure). Default cubature adds at most 20%.
TEST(Cubature, DefaultCubatureIsSafeOnAnUnstructuredBar) {
  test::BeamSpec spec = test::default_beam();
  spec.cuts = {1.0 / 3.0, 2.0 / 3.0};
  spec.dt = 1.0 / 60.0;
  SceneDesc exact_scene = test::make_beam_scene(spec);
  exact_scene.bodies[0].mesh = MeshSource{};
  exact_scene.bodies[0].mesh.tets = test::unstructured_bar(1.5e-5, "cubature_bar_mesh");
  ASSERT_TRUE(exact_scene.bodies[0].mesh.tets);
  exact_scene.settings.reconstruct = ReconstructMode::All;
  SceneDesc cub_scene = exact_scene;
  cub_scene.bodies[0].cubature = CubatureSettingsDesc{};  // every default
  cub_scene.bodies[0].cubature.domain = DomainCubature::Optimized;
  cub_scene.bodies[0].cubature.interface = InterfaceCubature::Uniform;
  SceneDesc paper_scene = cub_scene;  // the paper's rules: the linear part in the rule, no least size
  paper_scene.bodies[0].cubature.linear = CubatureLinearPart::Rule;
  paper_scene.bodies[0].cubature.min_samples = 0;
  SceneDesc full_scene = test::full_space_twin(exact_scene);
  full_scene.settings.newton_tolerance = 1e-9;
  const SceneDesc* scenes[4] = {&full_scene, &exact_scene, &cub_scene, &paper_scene};
  std::vector<Mat3X> x[4];
  for (int i = 0; i < 4; ++i) {
    std::string err;
    auto w = test::make_world(*scenes[i], &err);
    ASSERT_TRUE(w) << err;
    for (int k = 0; k < 90; ++k) {
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << st.message;
      x[i].push_back(w->positions(0));
    }
  }
  auto rms = [&](int i) {
    double sum = 0;
    long count = 0;
    for (std::size_t k = 0; k < x[0].size(); ++k) {
      sum += (x[i][k] - x[0][k]).colwise().squaredNorm().sum();
      count += x[0][k].cols();
    }
    return std::sqrt(sum / static_cast<double>(count));
  };
  const double exact = rms(1), cub = rms(2), paper = rms(3);
  std::printf("unstructured bar, %d vertices: RMS vertex error against full space %.3e m with exact forces, "
              "%.3e m with the default cubature (%+.1f%%), %.3e m with the paper's rules (%+.1f%%)\n",
              static_cast<int>(x[0][0].cols()), exact, cub, 100 * (cub / exact - 1), paper, 100 * (paper / exact - 1));
  EXPECT_LT(cub, 1.2 * exact);
  EXPECT_LT(cub, paper);  // measured +0.4% against +9.8%
}

}  // namespace
}  // namespace quilt
