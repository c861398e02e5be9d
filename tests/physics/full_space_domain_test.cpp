// Full-space domains (paper §7, issue 17): vertices simulated in world coordinates inside the
// unified solve, coupled to subspace domains by their shared tets. Checked against method
// full (the whole body one full-space domain: the same backward Euler step), the full-space
// static solve (complete bases elsewhere: exact; the paper's bases: no worse than without the
// full-space layer), full-space dynamics on the paper's beam, and momentum on a free spinning bar.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "systems/step/unified_pattern.hpp"
#include "systems/step/unified_solve.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/static_solve.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

using test::BeamSpec;
using Box = std::pair<Vec3, Vec3>;

// The box x ∈ [x0, x1] across the whole beam section.
Box slab(double x0, double x1) { return {Vec3(x0 - 1e-9, -1, -1), Vec3(x1 + 1e-9, 1, 1)}; }

std::unique_ptr<World> world_with(const BeamSpec& spec, const std::vector<Box>& full_space,
                                  bool full_space_interfaces = false) {
  SceneDesc scene = test::make_beam_scene(spec);
  scene.bodies[0].partition.full_space_boxes = full_space;
  scene.bodies[0].partition.full_space_interfaces = full_space_interfaces;
  std::string err;
  auto w = test::make_world(scene, &err);
  EXPECT_TRUE(w) << err;
  return w;
}

const PartitionData& partition_of(World& w) { return *w.registry().get<Partition>(w.entity(0)).data; }

int full_space_domains(World& w) {
  int k = 0;
  for (const DomainInfo& d : partition_of(w).domains) k += d.full_space ? 1 : 0;
  return k;
}

// The whole body one full-space domain steps exactly as method full with the same Newton
// iteration count: the same backward Euler step, written in mass-scaled coordinates.
TEST(FullSpaceDomain, WholeBodyEqualsMethodFull) {
  BeamSpec spec = test::default_beam();
  spec.size = Vec3(0.4, 0.1, 0.1);
  spec.cells = {8, 2, 2};
  spec.method = BodyMethod::Subspace;
  spec.cuts.clear();
  // β > 0: both methods then use the PSD-projected element stiffness in every solve (the
  // full-space Newton projects its first iteration; a reduced body projects when β > 0).
  spec.damping.beta = 2e-3;
  spec.settings.line_search = false;
  // From either Newton guess (FullSpaceGuess: a full-space domain's default is the predicted
  // positions, method full's the step start), both take the same steps.
  for (FullSpaceGuess guess : {FullSpaceGuess::Start, FullSpaceGuess::Predicted})
  for (int iterations : {1, 3}) {
    spec.settings.full_space_guess = guess;
    spec.settings.newton_iterations = iterations;
    spec.settings.newton_tolerance = 0.0;  // exactly `iterations` iterations
    BeamSpec full = spec;
    full.method = BodyMethod::Full;
    auto wf = world_with(spec, {slab(-1, 1)});
    std::string err;
    auto wr = test::make_world(test::make_beam_scene(full), &err);
    ASSERT_TRUE(wf && wr) << err;
    ASSERT_EQ(partition_of(*wf).domain_count(), 1);
    ASSERT_TRUE(partition_of(*wf).domains[0].full_space);
    const Mat3X rest = wr->positions(0);
    double worst = 0.0, peak = 0.0;
    for (int s = 0; s < 45; ++s) {
      ASSERT_TRUE(wf->step().ok());
      ASSERT_TRUE(wr->step().ok());
      const Mat3X a = wf->positions(0), b = wr->positions(0);
      worst = std::max(worst, (a - b).cwiseAbs().maxCoeff());
      peak = std::max(peak, (b - rest).cwiseAbs().maxCoeff());
    }
    std::printf("whole body full-space domain, guess %s, %d Newton iteration(s): max |x − x_full| = %.3e m over 45 "
                "steps (peak displacement %.3e m)\n", guess == FullSpaceGuess::Start ? "start" : "predicted", iterations,
                worst, peak);
    EXPECT_GT(peak, 1e-4);
    EXPECT_LT(worst, 1e-10 * std::max(peak, 1.0));
  }
}

// A cantilever damped to rest with complete bases in its subspace domains: the full-space
// interface layer changes nothing that a complete basis could not already represent, so the
// sag is the full-space static solve's to round-off (as without the layer).
BeamSpec complete_cut_beam() {
  BeamSpec b = test::default_beam();
  b.cells = {8, 1, 1};
  b.basis = BasisMethod::Complete;
  b.damping.alpha = 20.0;
  b.dt = 0.05;
  return b;
}

struct StaticCompare {
  double error = 0.0, sag = 0.0;
};

StaticCompare static_error(World& w, const Vec3& gravity, int steps) {
  for (int s = 0; s < steps; ++s) {
    const StepStatus st = w.step();
    if (!st.ok()) {
      ADD_FAILURE() << st.message;
      return {INFINITY, 0.0};
    }
  }
  const FemModel& fem = w.registry().get<FemModel>(w.entity(0));
  const Pins& pins = w.registry().get<Pins>(w.entity(0));
  const int n = w.vertex_count(0);
  VecX f_ext(3 * n);
  for (int k = 0; k < n; ++k) f_ext.segment<3>(3 * k) = fem.vertex_mass[k] * gravity;
  StaticSettings ss;
  ss.tolerance = 1e-12;
  ss.load_steps = 4;
  auto st = solve_static(*fem.assembly, pins, f_ext, ss);
  EXPECT_TRUE(st.ok()) << st.error().to_string();
  if (!st.ok()) return {INFINITY, 0.0};
  const Mat3X x_ref = Eigen::Map<const Mat3X>(st->x.data(), 3, n);
  const Mat3X X0 = Eigen::Map<const Mat3X>(fem.assembly->rest_x.data(), 3, n);
  return {(w.positions(0) - x_ref).cwiseAbs().maxCoeff(), (x_ref - X0).cwiseAbs().maxCoeff()};
}

TEST(FullSpaceDomain, CompleteBasesStaticEquilibriumEqualsFullSpace) {
  const BeamSpec spec = complete_cut_beam();
  auto w = world_with(spec, {slab(0.3, 0.65)});
  ASSERT_TRUE(w);
  ASSERT_EQ(partition_of(*w).domain_count(), 3);
  ASSERT_EQ(full_space_domains(*w), 1);
  EXPECT_EQ(partition_of(*w).domains[2].vertices.size(), 12u);  // the planes x = 0.375, 0.5, 0.625
  const StaticCompare c = static_error(*w, spec.gravity, 1500);
  std::printf("complete bases + full-space layer x ∈ [0.3, 0.65], damped out: max |x − x_static| = %.3e m, sag %.4f m (%.2e)\n",
              c.error, c.sag, c.error / c.sag);
  EXPECT_LT(c.error, 1e-7 * c.sag);
}

// The paper's beam in two plane domains × 20 interface-aware modes, with and without the
// full-space interface domain x ∈ [0.45, 0.55]: statics against the full-space static solve,
// dynamics against full-space backward Euler (2 s, tip).
TEST(FullSpaceDomain, InterfaceDomainOnThePapersBeamIsNoWorseThanWithout) {
  BeamSpec statics = test::default_beam();
  statics.damping.alpha = 20.0;
  statics.dt = 0.05;
  auto md_static = world_with(statics, {});
  auto fs_static = world_with(statics, {slab(0.45, 0.55)});
  ASSERT_TRUE(md_static && fs_static);
  ASSERT_EQ(full_space_domains(*fs_static), 1);
  const StaticCompare smd = static_error(*md_static, statics.gravity, 400);
  const StaticCompare sfs = static_error(*fs_static, statics.gravity, 400);
  std::printf("paper's beam, damped out: multidomain max |x − x_static| = %.3e m (%.3f%% of the sag), "
              "with the full-space layer %.3e m (%.3f%%)\n",
              smd.error, 100 * smd.error / smd.sag, sfs.error, 100 * sfs.error / sfs.sag);
  EXPECT_LE(sfs.error, smd.error);

  auto tips = [](World& w, int steps) {
    std::vector<Vec3> out{w.probe_samples()[0].position};
    for (int s = 0; s < steps; ++s) {
      const StepStatus st = w.step();
      if (!st.ok()) {
        ADD_FAILURE() << st.message;
        break;
      }
      out.push_back(w.probe_samples()[0].position);
    }
    return out;
  };
  // One Newton step (the paper's) and two: the layer's vertices are in world coordinates,
  // where one step from the step start is far less accurate than in the domains' rotating
  // frames (method full with one Newton step: 5.8% on this beam); from the predicted positions
  // it is not (0.92%), and the layer then beats the multidomain model's one-step floor. With a
  // second iteration both are at the discretisation floor.
  BeamSpec full = test::default_beam();
  full.method = BodyMethod::Full;
  full.settings.newton_tolerance = 1e-9;
  std::string err;
  auto wref = test::make_world(test::make_beam_scene(full), &err);
  ASSERT_TRUE(wref) << err;
  const int steps = static_cast<int>(std::lround(2.0 / full.dt));
  const auto ref = tips(*wref, steps);
  double peak = 0.0;
  for (const Vec3& p : ref) peak = std::max(peak, (p - ref[0]).norm());
  double e[2][2] = {{0, 0}, {0, 0}};  // [iterations − 1][with layer]
  for (int iterations : {1, 2})
    for (int layer : {0, 1}) {
      BeamSpec dyn = test::default_beam();
      dyn.settings.newton_iterations = iterations;
      auto w = world_with(dyn, layer ? std::vector<Box>{slab(0.45, 0.55)} : std::vector<Box>{});
      ASSERT_TRUE(w);
      const auto run = tips(*w, steps);
      ASSERT_EQ(run.size(), ref.size());
      for (std::size_t i = 0; i < ref.size(); ++i) e[iterations - 1][layer] = std::max(e[iterations - 1][layer], (run[i] - ref[i]).norm() / peak);
    }
  std::printf("paper's beam, 2 s, max tip error: 1 Newton step multidomain %.3f%% of the peak, with the full-space layer %.3f%%; "
              "2 iterations %.3f%% and %.3f%%\n", 100 * e[0][0], 100 * e[0][1], 100 * e[1][0], 100 * e[1][1]);
  EXPECT_LT(e[0][0], 0.006);           // the paper's one-step floor on this beam (0.48%)
  // The layer linearised at its predicted positions (FullSpaceGuess, measured 0.047%); from
  // the step start it was 0.62%, 1.29× the multidomain model's.
  EXPECT_LE(e[0][1], e[0][0]);
  EXPECT_LE(e[1][1], e[1][0]);         // measured 0.011% against 0.018%
}

// A free bar spinning with a full-space layer across its middle: the layer's frame is the
// world's, so the body has no common rigid frame and keeps backward Euler's own loss of
// angular momentum (the rotation issue's correction stands aside); linear momentum is kept.
TEST(FullSpaceDomain, SpinningBarKeepsLinearMomentumAndReportsItsAngularMomentum) {
  BeamSpec spec = test::default_beam();
  spec.size = Vec3(0.4, 0.1, 0.1);
  spec.cells = {8, 2, 2};
  spec.cuts = {0.2};
  spec.clamped = false;
  spec.gravity = Vec3::Zero();
  spec.modes = 12;
  spec.dt = 1.0 / 60.0;
  SceneDesc scene = test::make_beam_scene(spec);
  scene.bodies[0].initial.velocity = Vec3(0.3, 0, 0);
  scene.bodies[0].initial.angular_velocity = Vec3(0, 0, 10);
  // 0: two subspace domains; 1: with the full-space layer; 2: the same, 3 Newton iterations;
  // 3: method full (backward Euler converged).
  const char* what[4] = {"two subspace domains", "full-space layer x ∈ [0.15, 0.25]",
                         "full-space layer, 3 Newton iterations", "method full (converged)"};
  double ratio[4] = {0, 0, 0, 0};
  for (int run = 0; run < 4; ++run) {
    SceneDesc s = scene;
    if (run == 1 || run == 2) s.bodies[0].partition.full_space_boxes = {slab(0.15, 0.25)};
    if (run == 2) s.bodies[0].newton_iterations = 3;
    if (run == 3) {
      s.bodies[0].method = BodyMethod::Full;
      s.bodies[0].has_domains = false;
      s.bodies[0].partition = PartitionSettings{};
      s.settings.newton_tolerance = 1e-10;
    }
    std::string err;
    auto w = test::make_world(s, &err);
    ASSERT_TRUE(w) << err;
    const Vec3 P0 = test::linear_momentum(*w), L0 = test::angular_momentum(*w);
    double drift = 0.0;
    for (int k = 0; k < 60; ++k) {
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << what[run] << ", step " << k << ": " << st.message;
      drift = std::max(drift, (test::linear_momentum(*w) - P0).norm());
    }
    ratio[run] = test::angular_momentum(*w).norm() / L0.norm();
    std::printf("free bar at 10 rad/s, h = 1/60, %s: |L(1 s)|/|L(0)| = %.4f, max |P − P0| = %.2e of |P0| = %.3e\n",
                what[run], ratio[run], drift / P0.norm(), P0.norm());
    EXPECT_LT(drift, 1e-9 * P0.norm());
  }
  EXPECT_GT(ratio[0], 0.999);  // the common rigid frame keeps it (rotation issue)
  // With the layer the body is backward Euler's: converged, it loses what method full loses.
  EXPECT_NEAR(ratio[2], ratio[3], 0.1 * ratio[3]);
  EXPECT_LT(ratio[1], ratio[2]);  // one linearised step loses more (measured 0.13)
}

// full_space_interfaces turns the method's coupling layers into full-space domains: every tet
// that straddled two METIS domains is now an own element of a full-space domain.
TEST(FullSpaceDomain, InterfacesBecomeFullSpaceDomains) {
  BeamSpec spec = test::default_beam();
  spec.cuts = {0.3, 0.7};
  SceneDesc scene = test::make_beam_scene(spec);
  auto base = test::make_world(scene);
  ASSERT_TRUE(base);
  const std::vector<int> coupling = partition_of(*base).coupling_elements;
  auto w = world_with(spec, {}, true);
  ASSERT_TRUE(w);
  const PartitionData& p = partition_of(*w);
  EXPECT_EQ(full_space_domains(*w), 2);  // one per cut
  EXPECT_EQ(p.domain_count(), 5);
  const TetMesh& mesh = w->registry().get<TetMesh>(w->entity(0));
  for (int t : coupling)
    for (int v : mesh.tets[t]) EXPECT_TRUE(p.domains[p.domain_of_vertex[v]].full_space) << "tet " << t;
  for (int s = 0; s < 20; ++s) ASSERT_TRUE(w->step().ok());
}

// CHOLMOD's copy of A keeps a full-space block's element pattern only: it must hold every
// entry the assembly writes (its solve, and the Schur complement's, equal the block Cholesky
// of the dense matrix), and every N × N matrix of the system is zero outside that pattern
// (the assembly's passes visit nothing else, so an entry written outside it would never be
// cleared).
TEST(FullSpaceDomain, SparsePatternHoldsEveryEntry) {
  BeamSpec spec = test::default_beam();
  spec.cuts = {0.3, 0.7};
  auto w = world_with(spec, {slab(0.9, 1.0)}, true);  // three full-space domains: the two layers and the tip
  ASSERT_TRUE(w);
  EXPECT_EQ(full_space_domains(*w), 3);
  for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
  const SubspaceModel& model = w->registry().get<SubspaceModel>(w->entity(0));
  UnifiedSystem& sys = w->registry().get<UnifiedSystem>(w->entity(0));
  const SolverComparison c = compare_reduced_solvers(model, sys, 1);
  std::printf("N = %d, A_sparse %ld of %ld entries, block vs CHOLMOD relative difference %.2e\n", c.dimension,
              static_cast<long>(sys.A_sparse.nonZeros()), static_cast<long>(c.dimension) * c.dimension, c.max_difference);
  EXPECT_LT(c.max_difference, 1e-10);
  EXPECT_LT(sys.A_sparse.nonZeros(), static_cast<long>(c.dimension) * c.dimension / 2);
  ASSERT_GE(c.schur_ms, 0.0);
  EXPECT_EQ(model.solver, ReducedSolver::Schur);  // "auto" with full-space domains
  EXPECT_LT(c.schur_difference, 1e-10);
  Eigen::Matrix<char, Eigen::Dynamic, Eigen::Dynamic> on = Eigen::Matrix<char, Eigen::Dynamic, Eigen::Dynamic>::Zero(c.dimension, c.dimension);
  for_each_block(model, sys, [&](int r0, int nr, int c0, int nc) { on.block(r0, c0, nr, nc).setOnes(); });
  long outside = 0, nonzero_outside = 0;
  for (int j = 0; j < c.dimension; ++j)
    for (int i = 0; i < c.dimension; ++i) {
      if (on(i, j)) continue;
      ++outside;
      for (const MatX* M : {&sys.A, &sys.stiffness, &sys.damping, &sys.mass})
        if ((*M)(i, j) != 0.0) ++nonzero_outside;
    }
  EXPECT_GT(outside, static_cast<long>(c.dimension) * c.dimension / 2);
  EXPECT_EQ(nonzero_outside, 0);
}

TEST(FullSpaceDomain, SceneKeysAreCheckedByName) {
  const std::string head = "[[body]]\nname = \"beam\"\nmesh = { box = [1.0, 0.1, 0.1], cells = [20, 4, 4] }\n";
  auto ok = parse_scene(head + "method = \"multidomain\"\n[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.5]]\n"
                               "full_space_interfaces = true\nfull_space_rings = 1\n"
                               "[[body.full_space]]\nbox = [[0.2, -1, -1], [0.3, 1, 1]]\n",
                        "keys.toml");
  ASSERT_TRUE(ok.ok()) << ok.error().to_string();
  EXPECT_EQ(ok->bodies[0].partition.full_space_boxes.size(), 1u);
  EXPECT_TRUE(ok->bodies[0].partition.full_space_interfaces);
  EXPECT_EQ(ok->bodies[0].partition.full_space_rings, 1);
  auto refused = [&](const std::string& text, const std::string& key) {
    auto r = parse_scene(head + text, "keys.toml");
    ASSERT_FALSE(r.ok()) << text;
    EXPECT_NE(r.error().to_string().find(key), std::string::npos) << r.error().to_string();
  };
  refused("method = \"full\"\n[[body.full_space]]\nbox = [[0.2, -1, -1], [0.3, 1, 1]]\n", "full_space");
  refused("method = \"subspace\"\n[[body.full_space]]\nbox = [[0.2, -1, -1]]\n", "box");
  refused("method = \"subspace\"\n[[body.full_space]]\nbox = [[0.2, -1, -1], [0.3, 1, 1]]\nsize = 2\n", "size");
  refused("method = \"multidomain\"\n[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.5]]\nfull_space_rings = 2\n",
          "full_space_rings");
  // A box holding no vertex is refused when the body is built, naming the key.
  SceneDesc scene = test::make_beam_scene(test::default_beam());
  scene.bodies[0].partition.full_space_boxes = {{Vec3(5, 5, 5), Vec3(6, 6, 6)}};
  std::string err;
  EXPECT_FALSE(test::make_world(scene, &err));
  EXPECT_NE(err.find("full_space"), std::string::npos) << err;
}

}  // namespace
}  // namespace quilt
