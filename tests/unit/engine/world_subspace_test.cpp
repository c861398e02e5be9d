// World API on bodies simulated in domains: user forces, state setting, reconstruction modes,
// rollback, and the committed two-domain scene.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>

#include <Eigen/Geometry>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/probe.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "systems/step/domain_kinematics.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

test::BeamSpec free_box(BodyMethod method) {
  test::BeamSpec b = test::default_beam();
  b.size = Vec3(0.4, 0.1, 0.1);
  b.cells = {4, 1, 1};
  b.cuts = {0.2};
  b.method = method;
  b.clamped = false;
  b.gravity = Vec3::Zero();
  b.modes = 6;
  b.dt = 0.01;
  return b;
}

TEST(WorldSubspace, VertexForceGivesTheImpulseToAFreeBody) {
  for (BodyMethod method : {BodyMethod::Subspace, BodyMethod::Multidomain}) {
    std::string err;
    auto w = test::make_world(test::make_beam_scene(free_box(method)), &err);
    ASSERT_TRUE(w) << err;
    const Vec3 f(0.0, 3.0, -1.0);
    ASSERT_TRUE(w->apply_vertex_force(0, 7, f));
    ASSERT_TRUE(w->step().ok());
    // Σ m v' = h f: the force enters through G_kᵀ, whose v rows are the identity.
    EXPECT_LT((test::linear_momentum(*w) - 0.01 * f).norm(), 1e-12) << to_string(method);
    ASSERT_TRUE(w->step().ok());  // consumed: no further impulse
    EXPECT_LT((test::linear_momentum(*w) - 0.01 * f).norm(), 1e-12) << to_string(method);
  }
}

TEST(WorldSubspace, SetStateTakesARigidMotionExactly) {
  std::string err;
  auto w = test::make_world(test::make_beam_scene(free_box(BodyMethod::Multidomain)), &err);
  ASSERT_TRUE(w) << err;
  const int n = w->vertex_count(0);
  const Mat3X X0 = w->positions(0);
  const Mat3 R = Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()).toRotationMatrix();
  const Vec3 t(0.3, -0.1, 2.0), omega(0.5, -1.0, 2.0), vel(1.0, 0.0, 0.5);
  Mat3X x = (R * X0).colwise() + t, v(3, n);
  for (int k = 0; k < n; ++k) v.col(k) = vel + omega.cross(x.col(k) - t);
  ASSERT_TRUE(w->set_state(0, Eigen::Map<const VecX>(x.data(), 3 * n), Eigen::Map<const VecX>(v.data(), 3 * n)));
  EXPECT_LT((w->positions(0) - x).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((w->velocities(0) - v).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_FALSE(w->set_state(0, VecX::Zero(5), VecX::Zero(5)));
}

TEST(WorldSubspace, ReconstructionModesAgree) {
  Mat3X all_x;
  for (ReconstructMode mode : {ReconstructMode::All, ReconstructMode::Surface, ReconstructMode::Probes}) {
    test::BeamSpec b = free_box(BodyMethod::Multidomain);
    b.gravity = Vec3(0, 0, -9.81);
    b.clamped = true;
    b.settings.reconstruct = mode;
    std::string err;
    auto w = test::make_world(test::make_beam_scene(b), &err);
    ASSERT_TRUE(w) << err;
    for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
    const Mat3X x = w->positions(0);
    if (mode == ReconstructMode::All) all_x = x;
    EXPECT_EQ((x - all_x).cwiseAbs().maxCoeff(), 0.0);
    Mat3X surf;
    w->surface_positions(0, surf);
    const auto& sv = w->surface(0).vertices;
    for (std::size_t i = 0; i < sv.size(); ++i) EXPECT_EQ((surf.col(i) - x.col(sv[i])).norm(), 0.0);
    const int probe = w->registry().get<Probes>(w->entity(0)).list[0].vertex;
    EXPECT_EQ((w->probe_samples()[0].position - x.col(probe)).norm(), 0.0);
  }
}

// At a mode count no kernel is compiled for (fixed_modes.hpp), reconstruction takes its blocked
// runtime-size path: x = c + R (x̄ + U q), v = R U q̇ + v_c + ω × R(x̄ + U q), against U itself.
TEST(WorldSubspace, ReconstructionAtAnUncompiledModeCountIsTheBasisTimesQ) {
  for (int modes : {7, 13}) {
    test::BeamSpec b = free_box(BodyMethod::Multidomain);
    b.cells = {8, 2, 2};
    b.modes = modes;
    b.gravity = Vec3(0, 0, -9.81);
    b.clamped = true;
    b.settings.reconstruct = ReconstructMode::All;
    std::string err;
    auto w = test::make_world(test::make_beam_scene(b), &err);
    ASSERT_TRUE(w) << err;
    for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
    Registry& reg = w->registry();
    const SubspaceModel& m = reg.get<SubspaceModel>(w->entity(0));
    for (int r : m.modes) ASSERT_EQ(r, modes);
    const auto domains = gather_domains(reg, m, *m.partition);
    const Mat3X x = w->positions(0), v = w->velocities(0);
    double worst = 0.0, scale = 0.0;
    for (int vtx = 0; vtx < w->vertex_count(0); ++vtx) {
      const DomainRef& d = domains[m.partition->domain_of_vertex[vtx]];
      const int k = m.partition->local_index[vtx];
      const auto Uk = d.basis->U.middleRows<3>(3 * k);
      const Vec3 rl = d.frame->R * (rest_local(m.assembly->rest_x, *d.info, vtx) + Uk * d.reduced->q);
      const Vec3 xe = d.frame->c + rl;
      const Vec3 ve = d.frame->R * (Uk * d.reduced->qd) + d.frame->v + d.frame->w.cross(rl);
      worst = std::max({worst, (x.col(vtx) - xe).norm(), (v.col(vtx) - ve).norm()});
      scale = std::max(scale, (Uk * d.reduced->qd).norm());
    }
    EXPECT_GT(scale, 1e-6);  // the body deforms: the product is exercised
    EXPECT_LT(worst, 1e-12) << "r = " << modes;
  }
}

TEST(WorldSubspace, CommittedTwoDomainSceneRuns) {
  const std::filesystem::path scene = std::filesystem::path(QUILT_SOURCE_DIR) / "assets/scenes/beam_two_domains.toml";
  Warnings warnings;
  SceneDesc desc;
  {
    auto s = load_scene(scene.string());
    ASSERT_TRUE(s.ok()) << s.error().to_string();
    desc = s.value();
  }
  desc.bake_dir.clear();  // do not write caches into the source tree
  auto w = World::create(desc, warnings);
  ASSERT_TRUE(w.ok()) << w.error().to_string();
  EXPECT_TRUE(w.value()->registry().try_get<SubspaceModel>(w.value()->entity(0)) != nullptr);
  for (int s = 0; s < 20; ++s) ASSERT_TRUE(w.value()->step().ok());
  EXPECT_LT(w.value()->probe_samples()[0].position.z(), 0.05);  // it sags
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// state() and restore(): continuing from a restored state is the same computation, so it must
// give the same bits as never having stopped — for full space and for domains.
TEST(WorldState, RestoreThenStepIsBitIdentical) {
  for (BodyMethod method : {BodyMethod::Full, BodyMethod::Multidomain}) {
    test::BeamSpec b = free_box(method);
    b.clamped = true;
    b.gravity = Vec3(0, 0, -9.81);
    std::string err;
    auto a = test::make_world(test::make_beam_scene(b), &err);
    auto c = test::make_world(test::make_beam_scene(b), &err);
    ASSERT_TRUE(a && c) << err;
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(a->step().ok());
    const WorldState mid = a->state();
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(a->step().ok());
    ASSERT_TRUE(c->restore(mid).ok());
    for (int i = 0; i < 5; ++i) ASSERT_TRUE(c->step().ok());
    const Mat3X xa = a->positions(0), xc = c->positions(0);
    ASSERT_EQ(xa.size(), xc.size());
    EXPECT_EQ(std::memcmp(xa.data(), xc.data(), sizeof(double) * xa.size()), 0) << to_string(method);
    EXPECT_EQ(a->time(), c->time());
  }
}

TEST(WorldState, RestoreOfAnotherLayoutChangesNothing) {
  std::string err;
  auto a = test::make_world(test::make_beam_scene(free_box(BodyMethod::Multidomain)), &err);
  ASSERT_TRUE(a) << err;
  ASSERT_TRUE(a->step().ok());
  const Mat3X before = a->positions(0);
  WorldState s = a->state();
  s.bodies[0].domains[1].q.resize(s.bodies[0].domains[1].q.size() + 1);
  s.bodies[0].domains[0].c += Vec3(1, 0, 0);  // would move the body if half-applied
  const Status st = a->restore(s);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.error().message.find("domain 1 has"), std::string::npos) << st.error().to_string();
  EXPECT_EQ((a->positions(0) - before).norm(), 0.0);
}

}  // namespace
}  // namespace quilt
