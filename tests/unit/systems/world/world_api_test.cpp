// The game-facing World API: checked handles, bodies and rigid bodies added and removed while
// the world runs, bodies from in-memory meshes, held forces and impulses, setters, and render
// read-back into caller buffers.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>
#include <vector>

#include "quilt/engine/ecs/registry.hpp"
#include "quilt/quilt.hpp"

namespace quilt {
namespace {

/// A free 0.2 × 0.1 × 0.1 m box, generated; full space unless `domains`.
BodyDesc box_body(const std::string& name, bool domains, const Vec3& origin = Vec3::Zero()) {
  BodyDesc b;
  b.name = name;
  b.mesh.generated_box = true;
  b.mesh.box_size = Vec3(0.2, 0.1, 0.1);
  b.mesh.box_cells = {4, 2, 2};
  b.mesh.box_origin = origin;
  b.material.youngs_modulus = 1e5;
  if (domains) {
    b.method = BodyMethod::Multidomain;
    b.has_domains = true;
    b.partition.method = PartitionMethod::Planes;
    b.partition.planes = {Eigen::Vector4d(1.0, 0.0, 0.0, origin.x() + 0.1)};
    b.basis.modes = 6;
  }
  return b;
}

SceneDesc empty_scene(const Vec3& g = Vec3(0.0, 0.0, -9.81)) {
  SceneDesc s;
  s.settings.dt = 1.0 / 60.0;
  s.settings.gravity = g;
  return s;
}

// The two-domain block of box_body resting on a ground plane at z = `ground_z`.
SceneDesc block_on_ground(double ground_z) {
  SceneDesc s = empty_scene();
  s.bodies.push_back(box_body("block", true, Vec3(-0.1, -0.05, 0.0)));
  RigidDesc ground;
  ground.name = "ground";
  ground.shape = RigidShape::Plane;
  ground.normal = Vec3::UnitZ();
  ground.offset = ground_z;
  s.rigids.push_back(ground);
  return s;
}

std::unique_ptr<World> make_world(const SceneDesc& s, bool rigid_scenery = false) {
  Warnings w;
  CreateOptions o;
  o.rigid_scenery = rigid_scenery;
  auto r = World::create(s, w, o);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? std::move(r.value()) : nullptr;
}

TEST(WorldApi, EveryBadHandleGivesAnErrorOrAnEmptyResult) {
  auto world = make_world(empty_scene());
  ASSERT_TRUE(world);
  Warnings w;
  auto id = world->add_body(box_body("box", false), w);
  ASSERT_TRUE(id.ok()) << id.error().to_string();
  for (BodyId bad : {BodyId(-1), BodyId(1), BodyId(99), id.value() + (1 << 20)}) {
    SCOPED_TRACE(bad);
    EXPECT_FALSE(world->has_body(bad));
    EXPECT_EQ(world->body_name(bad), "");
    EXPECT_EQ(world->vertex_count(bad), 0);
    EXPECT_EQ(world->positions(bad).cols(), 0);
    EXPECT_EQ(world->velocities(bad).cols(), 0);
    EXPECT_TRUE(world->surface(bad).triangles.empty());
    Mat3X out(3, 7);
    world->surface_positions(bad, out);
    EXPECT_EQ(out.cols(), 0);
    EXPECT_FALSE(world->apply_vertex_force(bad, 0, Vec3::UnitX()).ok());
    EXPECT_FALSE(world->apply_vertex_impulse(bad, 0, Vec3::UnitX()).ok());
    EXPECT_FALSE(world->set_state(bad, VecX::Zero(3), VecX::Zero(3)).ok());
    EXPECT_FALSE(world->remove_body(bad).ok());
    std::vector<float> f(1000);
    std::vector<std::uint32_t> idx(1000);
    EXPECT_FALSE(world->write_surface_positions(bad, f).ok());
    EXPECT_FALSE(world->write_surface_normals(bad, f).ok());
    EXPECT_FALSE(world->copy_surface_indices(bad, idx).ok());
    std::vector<ContactPoint> c(4);
    EXPECT_EQ(world->contacts(bad, c), 0);
    EXPECT_EQ(world->contact_count(bad), 0);
    EXPECT_EQ(world->mass(bad), 0.0);
    EXPECT_FALSE(world->registry().alive(world->entity(bad)));
  }
  // Out-of-range vertices and too-small buffers on a good handle.
  EXPECT_FALSE(world->apply_vertex_force(id.value(), world->vertex_count(id.value()), Vec3::UnitX()).ok());
  EXPECT_FALSE(world->apply_vertex_force(id.value(), -1, Vec3::UnitX()).ok());
  EXPECT_FALSE(world->apply_vertex_force(id.value(), 0, Vec3::UnitX(), -1.0).ok());
  EXPECT_FALSE(world->apply_vertex_force(id.value(), 0, Vec3::UnitX(), NAN).ok());
  std::vector<float> small(3);
  EXPECT_FALSE(world->write_surface_positions(id.value(), small).ok());
  // Rigid handles on a world without rigid bodies (this segfaulted before).
  for (int bad : {-1, 0, 5}) {
    EXPECT_FALSE(world->has_rigid(bad));
    EXPECT_FALSE(world->rigid_state(bad).ok());
    EXPECT_FALSE(world->remove_rigid(bad).ok());
    EXPECT_FALSE(world->move_kinematic(bad, Vec3::Zero(), Vec3::Zero()).ok());
    EXPECT_FALSE(world->set_rigid_state(bad, {}).ok());
    Mat3X p;
    std::vector<std::array<int, 3>> t;
    world->rigid_surface(bad, p, t);
    EXPECT_EQ(p.cols(), 0);
  }
  RigidDesc box;
  EXPECT_FALSE(world->add_rigid(box, w).ok());  // no rigid scenery
  // Setters refuse nonsense and keep the old value.
  EXPECT_FALSE(world->set_dt(0.0).ok());
  EXPECT_FALSE(world->set_dt(NAN).ok());
  EXPECT_FALSE(world->set_gravity(Vec3(NAN, 0, 0)).ok());
  EXPECT_FALSE(world->set_max_substeps(0).ok());
  EXPECT_FALSE(world->set_thread_count(-1).ok());
  EXPECT_EQ(world->settings().dt, 1.0 / 60.0);
}

TEST(WorldApi, RemovedBodysIdStaysInvalidWhenItsSlotIsReused) {
  auto world = make_world(empty_scene());
  ASSERT_TRUE(world);
  Warnings w;
  const BodyId a = world->add_body(box_body("a", false), w).value();
  const BodyId b = world->add_body(box_body("b", false, Vec3(1, 0, 0)), w).value();
  EXPECT_FALSE(world->add_body(box_body("a", false), w).ok());  // names are unique
  ASSERT_TRUE(world->step().ok());
  ASSERT_TRUE(world->remove_body(a).ok());
  EXPECT_FALSE(world->has_body(a));
  EXPECT_FALSE(world->remove_body(a).ok());
  EXPECT_TRUE(world->has_body(b));
  EXPECT_EQ(world->body_name(b), "b");
  const BodyId c = world->add_body(box_body("c", false), w).value();
  EXPECT_NE(c, a);  // the same slot, a new generation
  EXPECT_FALSE(world->has_body(a));
  EXPECT_EQ(world->body_ids(), (std::vector<BodyId>{b, c}));
  EXPECT_EQ(world->find_body("c"), c);
  EXPECT_EQ(world->find_body("a"), -1);
  for (int i = 0; i < 3; ++i) ASSERT_FALSE(world->step().failed());
  EXPECT_EQ(world->state().bodies.size(), 2u);
}

TEST(WorldApi, ABodyAddedWhileRunningMovesAsOneBuiltWithTheWorld) {
  // Reference: the body in its own world from the start.
  SceneDesc alone = empty_scene();
  alone.bodies.push_back(box_body("late", true, Vec3(0, 1, 0)));
  auto ref = make_world(alone);
  ASSERT_TRUE(ref);
  // The same body added at step 10 to a world that was already running another body.
  auto world = make_world(empty_scene());
  ASSERT_TRUE(world);
  Warnings w;
  ASSERT_TRUE(world->add_body(box_body("early", true), w).ok());
  for (int i = 0; i < 10; ++i) ASSERT_FALSE(world->step().failed());
  const BodyId late = world->add_body(box_body("late", true, Vec3(0, 1, 0)), w).value();
  for (int i = 0; i < 20; ++i) {
    ASSERT_FALSE(world->step().failed());
    ASSERT_FALSE(ref->step().failed());
  }
  const Mat3X a = world->positions(late), b = ref->positions(0);
  ASSERT_EQ(a.cols(), b.cols());
  EXPECT_LE((a - b).cwiseAbs().maxCoeff(), 1e-12);
  // It fell under gravity for 20 steps (about 5.5 cm), not stayed put.
  EXPECT_GT((a - world->registry().get<TetMesh>(world->entity(late)).rest_positions).cwiseAbs().maxCoeff(), 0.03);
}

TEST(WorldApi, BodyFromAnInMemoryMeshEqualsTheGeneratedBox) {
  SceneDesc gen = empty_scene();
  gen.bodies.push_back(box_body("box", true));
  auto a = make_world(gen);
  ASSERT_TRUE(a);
  // The same tets, handed over in memory.
  auto mesh = std::make_shared<TetMesh>(a->registry().get<TetMesh>(a->entity(0)));
  BodyDesc mem = box_body("box", true);
  mem.mesh.generated_box = false;
  mem.mesh.tets = mesh;
  auto b = make_world(empty_scene());
  ASSERT_TRUE(b);
  Warnings w;
  ASSERT_TRUE(b->add_body(mem, w).ok());
  for (int i = 0; i < 15; ++i) {
    ASSERT_FALSE(a->step().failed());
    ASSERT_FALSE(b->step().failed());
  }
  EXPECT_EQ(a->positions(0), b->positions(b->body_ids()[0]));
  // A broken in-memory mesh is refused with the body named, and the world is unchanged.
  auto bad = std::make_shared<TetMesh>(*mesh);
  bad->tets[0][0] = 1 << 30;
  mem.name = "broken";
  mem.mesh.tets = bad;
  auto r = b->add_body(mem, w);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.error().to_string().find("body.broken"), std::string::npos) << r.error().to_string();
  EXPECT_EQ(b->body_count(), 1);
  ASSERT_FALSE(b->step().failed());
}

TEST(WorldApi, HeldForceActsOnEveryStepOfItsDurationAndImpulseChangesMomentumByItself) {
  SceneDesc s = empty_scene(Vec3::Zero());
  s.bodies.push_back(box_body("box", false));
  auto held = make_world(s), manual = make_world(s);
  ASSERT_TRUE(held && manual);
  const Vec3 f(0.0, 2.0, 0.0);
  ASSERT_TRUE(held->apply_vertex_force(0, 3, f, 0.1).ok());  // 6 steps of 1/60 s
  for (int i = 0; i < 10; ++i) {
    if (i < 6) {
      ASSERT_TRUE(manual->apply_vertex_force(0, 3, f).ok());
    }
    ASSERT_FALSE(held->advance(1.0 / 60.0).failed());
    ASSERT_FALSE(manual->step().failed());
  }
  EXPECT_EQ(held->positions(0), manual->positions(0));
  // Free, no gravity: the momentum is the force's impulse, 6 h f.
  EXPECT_NEAR((held->linear_momentum(0) - 6.0 / 60.0 * f).norm(), 0.0, 1e-10);

  auto kicked = make_world(s);
  ASSERT_TRUE(kicked);
  const Vec3 j(0.3, 0.0, -0.1);
  ASSERT_TRUE(kicked->apply_vertex_impulse(0, 0, j).ok());
  for (int i = 0; i < 5; ++i) ASSERT_FALSE(kicked->step().failed());
  EXPECT_NEAR((kicked->linear_momentum(0) - j).norm(), 0.0, 1e-10);
  kicked->clear_forces(0);
}

TEST(WorldApi, SettersChangeTheNextSteps) {
  SceneDesc s = empty_scene();
  s.bodies.push_back(box_body("box", false));
  auto world = make_world(s);
  ASSERT_TRUE(world);
  ASSERT_TRUE(world->set_gravity(Vec3::Zero()).ok());
  ASSERT_TRUE(world->set_dt(1.0 / 120.0).ok());
  ASSERT_TRUE(world->set_max_substeps(2).ok());
  const Mat3X x0 = world->positions(0);
  const StepStatus st = world->advance(0.1);  // 12 steps due, 2 taken
  EXPECT_TRUE(st.has(StepFlag::MaxSubStepsReached));
  EXPECT_EQ(world->stats().steps, 2);
  EXPECT_NEAR(world->time(), 2.0 / 120.0, 1e-15);
  EXPECT_LE((world->positions(0) - x0).cwiseAbs().maxCoeff(), 1e-12);  // no gravity: at rest

  const int before = omp_get_max_threads();
  ASSERT_TRUE(world->set_thread_count(1).ok());
  ASSERT_FALSE(world->step().failed());
  EXPECT_EQ(world->thread_count(), 1);
  EXPECT_EQ(omp_get_max_threads(), before);  // the world's count does not leak out
}

TEST(WorldApi, RenderBuffersMatchTheSurfaceAndNormalsPointOutward) {
  SceneDesc s = empty_scene();
  s.bodies.push_back(box_body("box", true));
  auto world = make_world(s);
  ASSERT_TRUE(world);
  for (int i = 0; i < 5; ++i) ASSERT_FALSE(world->step().failed());
  const int n = world->surface_vertex_count(0), t = world->surface_triangle_count(0);
  ASSERT_GT(n, 0);
  std::vector<float> x(3 * n), nrm(3 * n);
  std::vector<std::uint32_t> idx(3 * t);
  ASSERT_TRUE(world->copy_surface_indices(0, idx).ok());
  ASSERT_TRUE(world->write_surface_positions(0, x).ok());
  ASSERT_TRUE(world->write_surface_normals(0, nrm).ok());
  Mat3X ref;
  world->surface_positions(0, ref);
  Vec3 centre = ref.rowwise().mean();
  for (int v = 0; v < n; ++v) {
    for (int k = 0; k < 3; ++k) EXPECT_EQ(x[3 * v + k], static_cast<float>(ref(k, v)));
    const Vec3 nv(nrm[3 * v], nrm[3 * v + 1], nrm[3 * v + 2]);
    EXPECT_NEAR(nv.norm(), 1.0, 1e-6);
    EXPECT_GT(nv.dot(ref.col(v) - centre), 0.0) << "vertex " << v;  // a box: outward = away from the centre
  }
  for (std::uint32_t i : idx) EXPECT_LT(i, static_cast<std::uint32_t>(n));
}

TEST(WorldApi, KinematicPaddlePushesABodyAndDynamicBoxesComeAndGo) {
  SceneDesc s = empty_scene(Vec3::Zero());
  s.bodies.push_back(box_body("box", true));
  auto world = make_world(s, true);
  ASSERT_TRUE(world);
  Warnings w;
  RigidDesc pad;
  pad.name = "paddle";
  pad.shape = RigidShape::Box;
  pad.half_extents = Vec3(0.2, 0.02, 0.2);
  pad.kinematic = true;
  pad.position = Vec3(0.1, -0.1, 0.05);
  pad.velocity = Vec3(0.0, 0.5, 0.0);
  auto p = world->add_rigid(pad, w);
  ASSERT_TRUE(p.ok()) << p.error().to_string();
  pad.name = "heavy";
  pad.mass = 1.0;
  EXPECT_FALSE(world->add_rigid(pad, w).ok());  // kinematic bodies have no mass
  for (int i = 0; i < 30; ++i) ASSERT_FALSE(world->step().failed());
  // The paddle moved by its velocity and the box was pushed along at about its speed.
  const RigidStateRecord ps = world->rigid_state(p.value()).value();
  EXPECT_NEAR(ps.position.y(), -0.1 + 0.5 * 30.0 / 60.0, 1e-12);
  EXPECT_GT(world->linear_momentum(0).y() / world->mass(0), 0.3);
  ASSERT_TRUE(world->move_kinematic(p.value(), Vec3::Zero(), Vec3::Zero()).ok());
  ASSERT_TRUE(world->remove_rigid(p.value()).ok());
  EXPECT_FALSE(world->has_rigid(p.value()));
  for (int i = 0; i < 5; ++i) ASSERT_FALSE(world->step().failed());
  EXPECT_EQ(world->contact_count(0), 0);
  EXPECT_EQ(world->state().rigids.size(), 1u);  // the freed slot is still recorded (as empty)
  EXPECT_EQ(world->rigid_count(), 0);
}

// Rigid handles carry a generation: a removed body's id never names a body again, though a
// later add_rigid reuses its slot (a game spawning and removing projectiles keeps its rigid
// arrays the size of what lives); contacts report the current ids.
TEST(WorldApi, RigidIdsOfRemovedBodiesStayStaleWhenTheirSlotIsReused) {
  auto world = make_world(block_on_ground(-0.001), true);
  ASSERT_TRUE(world);
  EXPECT_EQ(world->find_rigid("ground"), 0);  // scene bodies: their slot, generation 0
  Warnings w;
  RigidDesc ball;
  ball.shape = RigidShape::Sphere;
  ball.radius = 0.03;
  ball.mass = 0.1;
  ball.position = Vec3(0.0, 0.0, 0.5);
  std::vector<RigidId> seen;
  RigidId last = -1;
  for (int round = 0; round < 50; ++round) {
    ball.name = "ball" + std::to_string(round);
    auto id = world->add_rigid(ball, w);
    ASSERT_TRUE(id.ok()) << id.error().to_string();
    for (RigidId old : seen) {
      EXPECT_NE(id.value(), old);
      EXPECT_FALSE(world->has_rigid(old));
      EXPECT_FALSE(world->rigid_state(old).ok());
      EXPECT_FALSE(world->set_rigid_state(old, {}).ok());
      EXPECT_EQ(world->rigid_desc(old), nullptr);
    }
    ASSERT_TRUE(world->has_rigid(id.value()));
    EXPECT_EQ(world->rigid_desc(id.value())->name, ball.name);
    EXPECT_EQ(world->find_rigid(ball.name), id.value());
    EXPECT_EQ(world->rigid_count(), 2);
    EXPECT_EQ(world->rigid_ids(), (std::vector<RigidId>{0, id.value()}));
    EXPECT_EQ(world->state().rigids.size(), 2u);  // one slot, reused: the arrays do not grow
    last = id.value();
    seen.push_back(last);
    if (round + 1 < 50) ASSERT_TRUE(world->remove_rigid(last).ok());
  }
  // The last ball drops on the block: its contacts name its current id.
  ASSERT_TRUE(world->set_rigid_state(last, {Vec3(0.0, 0.0, 0.15), Eigen::Quaterniond::Identity(), Vec3(0, 0, -1.0), Vec3::Zero()}).ok());
  bool touched = false;
  std::vector<ContactPoint> c(256);
  for (int i = 0; i < 60 && !touched; ++i) {
    ASSERT_FALSE(world->step().failed());
    const int n = world->contacts(0, c);
    for (int k = 0; k < n; ++k) touched = touched || c[static_cast<std::size_t>(k)].rigid == last;
  }
  EXPECT_TRUE(touched);
}

TEST(WorldApi, RemovingABodyInMidContactLeavesTheRigidBodyFallingOn) {
  SceneDesc s = block_on_ground(0.0);
  RigidDesc box;
  box.name = "box";
  box.shape = RigidShape::Box;
  box.half_extents = Vec3::Constant(0.03);
  box.mass = 0.5;
  box.position = Vec3(0.0, 0.0, 0.14);
  s.rigids.push_back(box);
  auto world = make_world(s);
  ASSERT_TRUE(world);
  int touching = 0;
  for (int i = 0; i < 60 && touching == 0; ++i) {
    ASSERT_FALSE(world->step().failed());
    std::vector<ContactPoint> c(64);
    const int n = world->contacts(0, c);
    for (int k = 0; k < std::min(n, 64); ++k) touching += c[static_cast<std::size_t>(k)].rigid == 1;
  }
  ASSERT_GT(touching, 0) << "the box reached the block";
  ASSERT_TRUE(world->remove_body(0).ok());
  for (int i = 0; i < 60; ++i) ASSERT_FALSE(world->step().failed());
  // Nothing holds the box up now: it falls from the block's top (z ≈ 0.13) to the ground plane,
  // where Bullet stops it (its own box–plane contact lets it sink about a centimetre).
  const RigidStateRecord after = world->rigid_state(1).value();
  EXPECT_LT(after.position.z(), 0.05);
  EXPECT_GT(after.position.z(), 0.0);
  EXPECT_EQ(world->body_count(), 0);
  EXPECT_EQ(world->state().bodies.size(), 0u);
}

}  // namespace
}  // namespace quilt
