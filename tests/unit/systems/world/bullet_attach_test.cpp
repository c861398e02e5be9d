// quilt in a game's own btDiscreteDynamicsWorld (quilt/bullet.hpp): the same block dropped on
// the same ground with the same box on it, once with quilt owning the rigid scene and once in a
// world the test owns, stepped by the test right after quilt's step (BulletStepping::Game) or by
// quilt (BulletStepping::Quilt). Identical bodies give identical results, bit for bit.
#include <gtest/gtest.h>

#include <memory>

#include "quilt/bullet.hpp"
#include "quilt/quilt.hpp"

namespace quilt {
namespace {

constexpr double kH = 1.0 / 90.0;
const Vec3 kGravity(0.0, 0.0, -9.81);
const Vec3 kBoxHalf = Vec3::Constant(0.06);
constexpr double kBoxMass = 2.0;

BodyDesc block() {
  BodyDesc b;
  b.name = "block";
  b.mesh.generated_box = true;
  b.mesh.box_size = Vec3(0.4, 0.2, 0.2);
  b.mesh.box_cells = {8, 4, 4};
  b.mesh.box_origin = Vec3(-0.2, -0.1, 0.05);
  b.method = BodyMethod::Multidomain;
  b.has_domains = true;
  b.partition.method = PartitionMethod::Planes;
  b.partition.planes = {Eigen::Vector4d(1.0, 0.0, 0.0, 0.0)};
  b.basis.modes = 8;
  b.material.youngs_modulus = 1e5;
  b.contact.friction = 0.5;
  return b;
}

SceneDesc scene() {
  SceneDesc s;
  s.settings.dt = kH;
  s.settings.gravity = kGravity;
  s.bodies.push_back(block());
  return s;
}

/// The game's own rigid scene: built the way quilt builds its own (box margin a thousandth of the
/// smallest half-extent, inertia m/3 (b² + c²), never sleeping), ground first.
struct GameWorld {
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher{&config};
  btDbvtBroadphase broadphase;
  btSequentialImpulseConstraintSolver solver;
  btDiscreteDynamicsWorld world{&dispatcher, &broadphase, &solver, &config};
  btStaticPlaneShape ground_shape{btVector3(0, 0, 1), 0.0};
  btBoxShape box_shape{btVector3(kBoxHalf.x(), kBoxHalf.y(), kBoxHalf.z())};
  std::unique_ptr<btRigidBody> ground, box, side;

  GameWorld() {
    world.setGravity(btVector3(kGravity.x(), kGravity.y(), kGravity.z()));
    btRigidBody::btRigidBodyConstructionInfo g(0.0, nullptr, &ground_shape);
    g.m_friction = 1.0;
    ground = std::make_unique<btRigidBody>(g);
    ground->setActivationState(DISABLE_DEACTIVATION);
    world.addRigidBody(ground.get());
    box_shape.setMargin(1e-3 * kBoxHalf.minCoeff());
    const Vec3 s = kBoxHalf.cwiseAbs2();
    const Vec3 inertia = kBoxMass / 3.0 * Vec3(s.y() + s.z(), s.x() + s.z(), s.x() + s.y());
    btRigidBody::btRigidBodyConstructionInfo b(kBoxMass, nullptr, &box_shape, btVector3(inertia.x(), inertia.y(), inertia.z()));
    b.m_startWorldTransform.setIdentity();
    b.m_startWorldTransform.setOrigin(btVector3(0.1, 0.0, 0.4));
    b.m_friction = 0.5;
    box = std::make_unique<btRigidBody>(b);
    box->setActivationState(DISABLE_DEACTIVATION);
    world.addRigidBody(box.get());
    // A second box beside the block lands on the Bullet ground: Bullet's own contact.
    b.m_startWorldTransform.setOrigin(btVector3(0.5, 0.0, 0.3));
    side = std::make_unique<btRigidBody>(b);
    side->setActivationState(DISABLE_DEACTIVATION);
    world.addRigidBody(side.get());
  }
  ~GameWorld() {
    world.removeRigidBody(side.get());
    world.removeRigidBody(box.get());
    world.removeRigidBody(ground.get());
  }
};

struct Outcome {
  Mat3X block;
  RigidStateRecord box, side;
};

Outcome run_owned(int steps) {
  SceneDesc s = scene();
  RigidDesc ground;
  ground.name = "ground";
  ground.shape = RigidShape::Plane;
  ground.normal = Vec3::UnitZ();
  ground.friction = 1.0;
  RigidDesc box;
  box.name = "box";
  box.shape = RigidShape::Box;
  box.half_extents = kBoxHalf;
  box.mass = kBoxMass;
  box.position = Vec3(0.1, 0.0, 0.4);
  box.friction = 0.5;
  RigidDesc side = box;
  side.name = "side";
  side.position = Vec3(0.5, 0.0, 0.3);
  s.rigids = {ground, box, side};
  Warnings w;
  auto world = World::create(s, w).value();
  for (int i = 0; i < steps; ++i) EXPECT_FALSE(world->step().failed());
  return {world->positions(0), world->rigid_state(1).value(), world->rigid_state(2).value()};
}

Outcome run_attached(int steps, BulletStepping stepping) {
  GameWorld game;
  Warnings w;
  CreateOptions o;
  o.rigid_scenery = true;
  auto world = World::create(scene(), w, o).value();
  EXPECT_TRUE(attach_bullet_world(*world, game.world, stepping).ok());
  EXPECT_EQ(adopt_bullet_body(*world, *game.ground, "ground").value(), 0);
  EXPECT_EQ(adopt_bullet_body(*world, *game.box, "box").value(), 1);
  EXPECT_EQ(adopt_bullet_body(*world, *game.side, "side").value(), 2);
  for (int i = 0; i < steps; ++i) {
    EXPECT_FALSE(world->step().failed());
    if (stepping == BulletStepping::Game) game.world.stepSimulation(kH, 0, kH);
  }
  return {world->positions(0), world->rigid_state(1).value(), world->rigid_state(2).value()};
}

TEST(BulletAttach, GameSteppedWorldEqualsQuiltOwnedBitForBit) {
  const int steps = 90;  // the box lands on the block, the block on the ground
  const Outcome owned = run_owned(steps);
  const Outcome game = run_attached(steps, BulletStepping::Game);
  const Outcome quilt = run_attached(steps, BulletStepping::Quilt);
  EXPECT_EQ(owned.block, game.block);
  EXPECT_EQ(owned.block, quilt.block);
  EXPECT_EQ(owned.box.position, game.box.position);
  EXPECT_EQ(owned.box.velocity, game.box.velocity);
  EXPECT_EQ(owned.box.orientation.coeffs(), game.box.orientation.coeffs());
  EXPECT_EQ(owned.box.position, quilt.box.position);
  EXPECT_EQ(owned.side.position, game.side.position);
  EXPECT_EQ(owned.side.orientation.coeffs(), game.side.orientation.coeffs());
  EXPECT_EQ(owned.side.position, quilt.side.position);
  EXPECT_NEAR(owned.side.position.z(), kBoxHalf.z(), 2e-3);  // resting on the Bullet ground
  // Something happened: the box fell about 17 cm onto the block and the block onto the ground.
  EXPECT_LT(owned.box.position.z(), 0.4 - 0.1);
  EXPECT_GT(owned.box.position.z(), 0.2);
  EXPECT_LT(owned.block.row(2).minCoeff(), 0.01);
}

TEST(BulletAttach, RefusesAnotherPrecisionAWorldWithRigidsAndAnotherGravity) {
  GameWorld game;
  Warnings w;
  CreateOptions o;
  o.rigid_scenery = true;
  auto world = World::create(scene(), w, o).value();
  auto st = detail::attach_bullet_world(*world, &game.world, sizeof(float), BulletStepping::Game);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.error().message.find("4-byte btScalar"), std::string::npos) << st.error().message;
  EXPECT_FALSE(adopt_bullet_body(*world, *game.box, "box").ok()) << "no world attached yet";

  game.world.setGravity(btVector3(0, 0, -9.8));
  EXPECT_FALSE(attach_bullet_world(*world, game.world, BulletStepping::Game).ok());
  game.world.setGravity(btVector3(kGravity.x(), kGravity.y(), kGravity.z()));

  auto plain = World::create(scene(), w).value();  // no rigid scenery: no contact proxies
  EXPECT_FALSE(attach_bullet_world(*plain, game.world, BulletStepping::Game).ok());

  ASSERT_TRUE(attach_bullet_world(*world, game.world, BulletStepping::Game).ok());
  EXPECT_TRUE(adopt_bullet_body(*world, *game.box, "box").ok());
  EXPECT_FALSE(adopt_bullet_body(*world, *game.box, "box again").ok());  // once
  // A removed adopted body stays in the game's world.
  ASSERT_TRUE(world->remove_rigid(0).ok());
  EXPECT_TRUE(game.box->isInWorld());
  world.reset();
  EXPECT_TRUE(game.box->isInWorld());
}

}  // namespace
}  // namespace quilt
