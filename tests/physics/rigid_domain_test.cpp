// Rigid domains (`[[body.basis.domain]] modes = 0`, issue 18): a domain with no deformation
// modes moves as one rigid body coupled to its neighbours by the ordinary elastic forces of
// the tets between them. Checked against an independent six-unknown equilibrium of the full
// mesh with those vertices held rigid, and by the invariants a rigid piece must keep.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

Mat3 rotation_exp(const Vec3& w) {
  const double a = w.norm();
  return a > 0.0 ? Mat3(Eigen::AngleAxisd(a, w / a)) : Mat3::Identity();
}

const PartitionData& partition_of(World& w) { return *w.registry().get<Partition>(w.entity(0)).data; }

void make_rigid(SceneDesc& s, std::initializer_list<int> domains) {
  for (int d : domains) s.bodies[0].basis.domain_modes.emplace_back(d, 0);
}

// Static equilibrium of the whole mesh under gravity when the vertices of `free_set` move as
// one rigid body (x_i = c + R(X_i − c̄)) and every other vertex stays at rest: Newton on the
// six rigid unknowns with the full-space forces and stiffness (its Hessian drops the
// rotation's second-order term, so it converges linearly, to the same point).
Mat3X rigid_equilibrium(const FemAssembly& fem, const VecX& mass, const std::vector<int>& free_set,
                        const Vec3& gravity) {
  const int n = fem.vertex_count;
  VecX x = fem.rest_x;
  Vec3 c_bar = Vec3::Zero();
  double m_sum = 0.0;
  for (int i : free_set) c_bar += mass[i] * fem.rest_x.segment<3>(3 * i), m_sum += mass[i];
  c_bar /= m_sum;
  Vec3 c = c_bar;
  Mat3 R = Mat3::Identity();
  VecX f(3 * n);
  SparseMat K = fem.pattern;
  const int m = static_cast<int>(free_set.size());
  for (int it = 0; it < 400; ++it) {
    for (int i : free_set) x.segment<3>(3 * i) = c + R * (fem.rest_x.segment<3>(3 * i) - c_bar);
    compute_forces_and_stiffness(fem, x, f, K, false);
    MatX J = MatX::Zero(3 * n, 6);
    Vec6 g = Vec6::Zero();
    for (int k = 0; k < m; ++k) {
      const int i = free_set[k];
      const Vec3 r = x.segment<3>(3 * i) - c;
      const Vec3 fi = f.segment<3>(3 * i) + mass[i] * gravity;
      g.head<3>() += fi;
      g.tail<3>() += r.cross(fi);
      J.block<3, 3>(3 * i, 0).setIdentity();
      J.block<3, 3>(3 * i, 3) = -skew(r);
    }
    if (g.norm() < 1e-11 * m_sum * gravity.norm()) break;
    const Mat6 H = J.transpose() * (K * J);
    const Vec6 d = H.ldlt().solve(g);
    c += d.head<3>();
    R = rotation_exp(Vec3(d.tail<3>())) * R;
  }
  for (int i : free_set) x.segment<3>(3 * i) = c + R * (fem.rest_x.segment<3>(3 * i) - c_bar);
  return Eigen::Map<const Mat3X>(x.data(), 3, n);
}

// A clamped beam in two rigid domains: the anchored one cannot move at all, the other hangs on
// the one layer of coupling tets. Settled by damping, it must rest where the full mesh with
// those vertices held rigid is in equilibrium — the coupling layer's exact elastic force, not
// a stiffness of our choosing, carries the load.
TEST(RigidDomain, HangsWhereTheFullMeshHeldRigidIsInEquilibrium) {
  test::BeamSpec spec = test::default_beam();
  spec.cells = {16, 3, 3};
  spec.cuts = {0.5};
  spec.dt = 1.0 / 60.0;
  spec.damping.alpha = 4.0;
  SceneDesc scene = test::make_beam_scene(spec);
  make_rigid(scene, {0, 1});
  std::string error;
  auto w = test::make_world(scene, &error);
  ASSERT_TRUE(w) << error;
  const PartitionData& part = partition_of(*w);
  ASSERT_EQ(part.domain_count(), 2);
  const int free_domain = part.domains[0].anchored ? 1 : 0;
  ASSERT_TRUE(part.domains[1 - free_domain].anchored);
  ASSERT_FALSE(part.domains[free_domain].anchored);
  for (int s = 0; s < 600; ++s) {
    const StepStatus st = w->step();
    ASSERT_TRUE(st.ok()) << st.message;
  }
  const FemModel& model = w->registry().get<FemModel>(w->entity(0));
  const Mat3X ref = rigid_equilibrium(*model.assembly, model.vertex_mass, part.domains[free_domain].vertices,
                                      scene.settings.gravity);
  const Mat3X x = w->positions(0);
  const Mat3X X0 = Eigen::Map<const Mat3X>(model.assembly->rest_x.data(), 3, x.cols());
  const double sag = (ref - X0).cwiseAbs().maxCoeff();
  const double err = (x - ref).cwiseAbs().maxCoeff();
  std::printf("rigid half-beam on its coupling layer: largest displacement %.4e m, against the rigid-held full "
              "mesh %.2e m (%.2e of it)\n", sag, err, err / sag);
  EXPECT_GT(sag, 1e-3);  // it really hangs: a frozen body would fail the comparison
  EXPECT_LT(err, 1e-6 * sag);
  for (int v : part.domains[1 - free_domain].vertices) EXPECT_EQ((x.col(v) - X0.col(v)).norm(), 0.0);
}

// A free bar in three domains, the middle one rigid, spinning and flexing: the middle keeps
// every pairwise distance, the ends deform, and the body keeps its momenta (MomentumCorrection
// treats a rigid domain like any other).
struct SolverPath {
  const char* name;
  TangentModel tangent;
  ReducedSolver solver;
  InertiaModel inertia;
  int newton_iterations;
};

class RigidDomainSolvers : public ::testing::TestWithParam<SolverPath> {};

TEST_P(RigidDomainSolvers, StaysRigidInsideAFreeSpinningBodyThatKeepsItsMomentum) {
  const SolverPath path = GetParam();
  test::BeamSpec spec = test::default_beam();
  spec.settings.tangent = path.tangent;
  spec.settings.reduced_solver = path.solver;
  spec.settings.inertia = path.inertia;
  spec.settings.newton_iterations = path.newton_iterations;
  spec.cells = {18, 3, 3};
  spec.cuts = {0.34, 0.67};
  spec.modes = 10;
  spec.linear_modes = 8;
  spec.clamped = false;
  spec.gravity = Vec3::Zero();
  spec.dt = 1.0 / 60.0;
  SceneDesc scene = test::make_beam_scene(spec);
  scene.bodies[0].initial.angular_velocity = Vec3(0.0, 2.0, 6.0);
  scene.bodies[0].initial.velocity = Vec3(0.3, 0.0, 0.0);
  std::string error;
  auto w = test::make_world(scene, &error);
  ASSERT_TRUE(w) << error;
  int middle = -1;
  for (int d = 0; d < partition_of(*w).domain_count(); ++d) {
    const Vec3 c = partition_of(*w).domains[d].rest_com;
    if (c.x() > 0.3 && c.x() < 0.7) middle = d;
  }
  ASSERT_GE(middle, 0);
  scene.bodies[0].basis.domain_modes = {{middle, 0}};
  w = test::make_world(scene, &error);
  ASSERT_TRUE(w) << error;
  const PartitionData& part = partition_of(*w);
  ASSERT_EQ(part.domain_count(), 3);
  const std::vector<int>& mid = part.domains[middle].vertices;
  const Mat3X X0 = w->positions(0);
  const VecX& mass = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
  // Angular momentum about the moving centre of mass (a free body's p is constant).
  auto about_centre = [&](const Mat3X& x, const Vec3& p) {
    return Vec3(test::angular_momentum(*w) - (x * mass / w->mass(0)).cross(p));
  };
  const Vec3 p0 = test::linear_momentum(*w), L0 = about_centre(X0, p0);
  double worst_distance = 0.0, end_strain = 0.0, L_drift = 0.0, p_drift = 0.0;
  for (int s = 0; s < 60; ++s) {
    const StepStatus st = w->step();
    ASSERT_TRUE(st.ok()) << st.message;
    const Mat3X x = w->positions(0);
    for (std::size_t a = 0; a < mid.size(); a += 7)
      for (std::size_t b = a + 1; b < mid.size(); b += 5) {
        const double d0 = (X0.col(mid[a]) - X0.col(mid[b])).norm();
        worst_distance = std::max(worst_distance, std::abs((x.col(mid[a]) - x.col(mid[b])).norm() - d0) / d0);
      }
    for (int d = 0; d < 3; ++d) {
      if (d == middle) continue;
      const std::vector<int>& vs = part.domains[d].vertices;
      for (std::size_t a = 1; a < vs.size(); a += 3) {
        const double d0 = (X0.col(vs[a]) - X0.col(vs[0])).norm();
        end_strain = std::max(end_strain, std::abs((x.col(vs[a]) - x.col(vs[0])).norm() - d0) / d0);
      }
    }
    const Vec3 p = test::linear_momentum(*w);
    const Vec3 L = about_centre(x, p);
    L_drift = std::max(L_drift, std::abs(L.norm() - L0.norm()) / L0.norm());
    p_drift = std::max(p_drift, (p - p0).norm() / p0.norm());
  }
  std::printf("free bar, rigid middle domain (%s): pairwise distance change in it %.1e, in the ends up to %.1e; "
              "||L|-|L0||/|L0| %.1e, |Δp|/|p0| %.1e\n", path.name, worst_distance, end_strain, L_drift, p_drift);
  EXPECT_LT(worst_distance, 1e-12);
  EXPECT_GT(end_strain, 1e-5);  // the ends do deform: the spin stretches them
  EXPECT_LT(L_drift, 1e-9);
  EXPECT_LT(p_drift, 1e-11);  // round-off of 60 solves (CHOLMOD: 1.2e-12)
}

INSTANTIATE_TEST_SUITE_P(
    Paths, RigidDomainSolvers,
    ::testing::Values(SolverPath{"paper's step", TangentModel::Auto, ReducedSolver::Block, InertiaModel::Paper, 0},
                      SolverPath{"full tangent, LU, 3 Newton iterations", TangentModel::Full, ReducedSolver::Lu,
                                 InertiaModel::Exact, 3},
                      SolverPath{"CHOLMOD", TangentModel::Symmetric, ReducedSolver::Cholmod, InertiaModel::Paper, 0}),
    [](const ::testing::TestParamInfo<SolverPath>& i) {
      return std::string(i.param.tangent == TangentModel::Full ? "FullTangent" :
                         i.param.solver == ReducedSolver::Cholmod ? "Cholmod" : "Paper");
    });

// The scene key accepts 0 and the bake keeps the others' counts.
TEST(RigidDomain, TheBasisOfARigidDomainHasNoColumnsAndTheOthersKeepTheirs) {
  test::BeamSpec spec = test::default_beam();
  spec.cells = {12, 2, 2};
  spec.cuts = {0.5};
  spec.modes = 8;
  spec.linear_modes = 6;
  SceneDesc scene = test::make_beam_scene(spec);
  make_rigid(scene, {1});
  std::string error;
  auto w = test::make_world(scene, &error);
  ASSERT_TRUE(w) << error;
  const WorldState st = w->state();
  ASSERT_EQ(st.bodies.size(), 1u);
  ASSERT_EQ(st.bodies[0].domains.size(), 2u);
  EXPECT_EQ(st.bodies[0].domains[0].q.size(), 8);
  EXPECT_EQ(st.bodies[0].domains[1].q.size(), 0);
}

// With domain and interface cubature and the bake caches on disk: the rigid domain gets an
// empty rule (no reduced force to fit), the groups it owns a slot of are trained on its rigid
// rows, and a second world built from the cached files steps to the same bits.
TEST(RigidDomain, BakesCubatureAndReloadsItsCachesBitForBit) {
  test::BeamSpec spec = test::default_beam();
  spec.cells = {18, 3, 3};
  spec.cuts = {0.34, 0.67};
  spec.modes = 10;
  spec.linear_modes = 8;
  SceneDesc scene = test::make_beam_scene(spec);
  scene.bodies[0].basis.domain_modes = {{2, 0}};
  scene.bodies[0].cubature.domain = DomainCubature::Optimized;
  scene.bodies[0].cubature.interface = InterfaceCubature::Uniform;
  const std::string dir = test::scratch_dir("rigid_domain_bake");
  std::filesystem::remove_all(dir);
  scene.path = dir + "/beam.toml";
  scene.bake_dir = dir + "/bakes";
  auto run = [&](bool* baked) {
    std::string error;
    auto w = test::make_world(scene, &error);
    EXPECT_TRUE(w) << error;
    if (!w) return Mat3X();
    const BakeFiles files = w->bake_files(0);
    if (baked) *baked = std::filesystem::exists(files.directory + "/" + files.cubature);
    for (int s = 0; s < 40; ++s) {
      const StepStatus st = w->step();
      EXPECT_TRUE(st.ok()) << st.message;
    }
    return w->positions(0);
  };
  bool cached = false;
  const Mat3X first = run(&cached);
  ASSERT_TRUE(cached) << "the cubature cache was not written";
  const Mat3X second = run(nullptr);
  ASSERT_EQ(first.cols(), second.cols());
  EXPECT_TRUE((first.array() == second.array()).all()) << (first - second).cwiseAbs().maxCoeff();
  // The clamped beam sags under gravity, the rigid tip domain with it.
  EXPECT_LT(first.row(2).minCoeff(), -1e-3);
}

}  // namespace
}  // namespace quilt
