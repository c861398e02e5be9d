// The embedding API: fixed-step accumulator, buffered user forces, probes, failure rollback.
#include <gtest/gtest.h>

#include "quilt/components/basis.hpp"
#include "quilt/components/domain.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/sandwich_terms.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/quilt.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

SceneDesc free_box_scene(double dt, int max_substeps) {
  SceneDesc s;
  s.path = "test";
  s.settings.dt = dt;
  s.settings.max_substeps = max_substeps;
  s.settings.gravity = Vec3::Zero();
  BodyDesc b;
  b.name = "box";
  b.mesh.generated_box = true;
  b.mesh.box_size = Vec3(0.2, 0.1, 0.1);
  b.mesh.box_cells = {2, 1, 1};
  b.probes.push_back({"corner", Vec3(0.21, 0.11, -0.01)});
  s.bodies.push_back(b);
  return s;
}

std::unique_ptr<World> make_world(const SceneDesc& s) {
  Warnings w;
  auto r = World::create(s, w);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  EXPECT_TRUE(w.empty());
  return std::move(r.value());
}

TEST(World, AdvanceTakesFixedStepsAndCarriesTheRemainder) {
  auto world = make_world(free_box_scene(1.0 / 60.0, 4));
  StepStatus s = world->advance(1.0 / 30.0);
  EXPECT_TRUE(s.ok());
  EXPECT_EQ(world->stats().steps, 2);
  EXPECT_NEAR(world->time(), 2.0 / 60.0, 1e-12);
  world->advance(0.5 / 60.0);
  EXPECT_EQ(world->stats().steps, 2);
  EXPECT_NEAR(world->interpolation_alpha(), 0.5, 1e-9);
  world->advance(0.5 / 60.0);
  EXPECT_EQ(world->stats().steps, 3);
}

TEST(World, MaxSubStepsGuardDropsTimeAndSaysSo) {
  auto world = make_world(free_box_scene(1.0 / 60.0, 2));
  StepStatus s = world->advance(0.5);
  EXPECT_EQ(world->stats().steps, 2);
  EXPECT_TRUE(s.has(StepFlag::MaxSubStepsReached));
  EXPECT_FALSE(s.failed());
}

// A force m_k·a on every vertex translates the free body uniformly: v = a·h after one step,
// and the force is consumed (the velocity stays a·h on the next step).
TEST(World, VertexForcesAreConsumedByOneStep) {
  auto world = make_world(free_box_scene(0.01, 4));
  const Vec3 a(0.0, 2.0, 0.0);
  Registry& reg = world->registry();
  const VecX& mass = reg.get<FemModel>(world->entity(0)).vertex_mass;
  for (int k = 0; k < world->vertex_count(0); ++k)
    ASSERT_TRUE(world->apply_vertex_force(0, k, mass[k] * a));
  ASSERT_TRUE(world->step().ok());
  for (int k = 0; k < world->vertex_count(0); ++k)
    EXPECT_LT((world->velocities(0).col(k) - a * 0.01).norm(), 1e-9);
  ASSERT_TRUE(world->step().ok());
  for (int k = 0; k < world->vertex_count(0); ++k)
    EXPECT_LT((world->velocities(0).col(k) - a * 0.01).norm(), 1e-9);
  EXPECT_FALSE(world->apply_vertex_force(0, world->vertex_count(0), a));
  EXPECT_FALSE(world->apply_vertex_force(1, 0, a));
  EXPECT_FALSE(world->apply_vertex_force(0, 0, Vec3(NAN, 0, 0)));
}

TEST(World, ProbeTracksNearestVertex) {
  auto world = make_world(free_box_scene(0.01, 4));
  auto samples = world->probe_samples();
  ASSERT_EQ(samples.size(), 1u);
  EXPECT_EQ(samples[0].body, "box");
  EXPECT_EQ(samples[0].probe, "corner");
  EXPECT_LT((samples[0].position - Vec3(0.2, 0.1, 0.0)).norm(), 1e-12);
  EXPECT_EQ(world->find_body("box"), 0);
  EXPECT_EQ(world->find_body("nope"), -1);
}

TEST(World, FailedStepKeepsLastValidStateAndNamesTheBody) {
  auto world = make_world(free_box_scene(0.01, 4));
  ASSERT_TRUE(world->step().ok());
  const Mat3X before = world->positions(0);
  ASSERT_TRUE(world->apply_vertex_force(0, 0, Vec3(1e306, 0, 0)));
  StepStatus s = world->step();
  ASSERT_TRUE(s.failed());
  EXPECT_NE(s.message.find("box"), std::string::npos) << s.message;
  EXPECT_EQ(world->positions(0), before);
  EXPECT_TRUE(world->positions(0).allFinite());
  EXPECT_EQ(world->stats().failed_steps, 1);
  EXPECT_EQ(world->stats().steps, 1);
  EXPECT_TRUE(world->step().ok());  // the world is usable again
}

TEST(World, SetStateRejectsBadInput) {
  auto world = make_world(free_box_scene(0.01, 4));
  const int n = world->vertex_count(0);
  VecX x = VecX::Zero(3 * n), v = VecX::Zero(3 * n);
  EXPECT_TRUE(world->set_state(0, x, v));
  x[0] = NAN;
  EXPECT_FALSE(world->set_state(0, x, v));
  EXPECT_FALSE(world->set_state(0, VecX::Zero(3), v));
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// A body with [body.domains] is baked at load: one entity per domain (Basis, SandwichTerms)
// and per interface (Coupling), the Partition on the body.
TEST(World, BakedBodyGetsDomainAndCouplingEntities) {
  SceneDesc s = free_box_scene(0.01, 4);
  s.bake_dir = test::scratch_dir("world_bake");
  BodyDesc& b = s.bodies[0];
  b.mesh.box_cells = {8, 2, 2};
  b.has_domains = true;
  b.partition.method = PartitionMethod::Planes;
  b.partition.planes.push_back(Eigen::Vector4d(1, 0, 0, 0.1));
  b.basis.modes = 6;
  b.basis.linear_modes = 4;
  Warnings w;
  CreateOptions opts;
  opts.force_bake = true;
  auto world = World::create(s, w, opts);
  ASSERT_TRUE(world.ok()) << world.error().to_string();
  Registry& reg = world.value()->registry();
  const Entity body = world.value()->entity(0);
  ASSERT_NE(reg.try_get<Partition>(body), nullptr);
  EXPECT_EQ(reg.get<Partition>(body).data->domain_count(), 2);
  int domains = 0, couplings = 0;
  reg.view<Domain, Basis, SandwichTerms>().each([&](Entity, Domain& d, Basis& basis, SandwichTerms&) {
    EXPECT_EQ(d.body, body);
    EXPECT_EQ(basis.data->U.cols(), 6);
    ++domains;
  });
  reg.view<Coupling>().each([&](Entity, Coupling& c) {
    EXPECT_EQ(c.body, body);
    ++couplings;
  });
  EXPECT_EQ(domains, 2);
  EXPECT_EQ(couplings, 1);
  // Loading again reuses the cache.
  auto again = World::create(s, w);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again.value()->registry().get<BakeReport>(again.value()->entity(0)).from_cache);
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// The render surface of a box is its boundary: every surface vertex lies on a box face, the
// interior vertices are left out, and surface_positions reads exactly those vertices.
TEST(World, RenderSurfaceIsTheBoundary) {
  SceneDesc s = free_box_scene(0.01, 4);
  s.bodies[0].mesh.box_cells = {4, 2, 2};  // 5×3×3 vertices, one interior line of 3
  auto world = make_world(s);
  const RenderSurface& surf = world->surface(0);
  EXPECT_EQ(surf.vertices.size(), 45u - 3u);
  EXPECT_EQ(surf.triangles.size(), 2u * (2 * 4 * 2 + 2 * 2 * 2 + 2 * 4 * 2));
  Mat3X x;
  world->surface_positions(0, x);
  ASSERT_EQ(x.cols(), static_cast<Eigen::Index>(surf.vertices.size()));
  for (std::size_t i = 0; i < surf.vertices.size(); ++i)
    EXPECT_EQ(x.col(i), world->positions(0).col(surf.vertices[i]));
}

}  // namespace
}  // namespace quilt
