// A game that owns its Bullet world (ground and a stack of boxes) and lets quilt simulate a soft
// block in it: quilt applies the contact reactions during its step, the game steps its own
// btDiscreteDynamicsWorld right after (BulletStepping::Game), as it would with no quilt at all.
// Usage: bullet_world [FRAMES]   (exit 0: no step failed and the boxes came to rest on the block)
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include "quilt/bullet.hpp"
#include "quilt/quilt.hpp"

int main(int argc, char** argv) {
  const int frames = argc > 1 ? std::atoi(argv[1]) : 180;
  const double h = 1.0 / 90.0;
  if (const std::string abi = quilt::check_abi(); !abi.empty()) {
    std::fprintf(stderr, "%s\n", abi.c_str());
    return 1;
  }

  // The game's physics, as it was before quilt.
  btDefaultCollisionConfiguration config;
  btCollisionDispatcher dispatcher(&config);
  btDbvtBroadphase broadphase;
  btSequentialImpulseConstraintSolver solver;
  btDiscreteDynamicsWorld bullet(&dispatcher, &broadphase, &solver, &config);
  bullet.setGravity(btVector3(0, 0, -9.81));
  btStaticPlaneShape ground_shape(btVector3(0, 0, 1), 0.0);
  btRigidBody ground(btRigidBody::btRigidBodyConstructionInfo(0.0, nullptr, &ground_shape));
  bullet.addRigidBody(&ground);
  btBoxShape box_shape(btVector3(0.05, 0.05, 0.05));
  btVector3 inertia;
  box_shape.calculateLocalInertia(1.0, inertia);
  std::vector<std::unique_ptr<btRigidBody>> boxes;
  for (int i = 0; i < 3; ++i) {
    btRigidBody::btRigidBodyConstructionInfo info(1.0, nullptr, &box_shape, inertia);
    info.m_startWorldTransform.setIdentity();
    info.m_startWorldTransform.setOrigin(btVector3(-0.1 + 0.1 * i, 0.0, 0.45 + 0.12 * i));
    info.m_friction = 0.6;
    boxes.push_back(std::make_unique<btRigidBody>(info));
    bullet.addRigidBody(boxes.back().get());
  }

  // quilt's soft block on the ground, in two domains.
  quilt::SceneDesc scene;
  scene.settings.dt = h;
  scene.settings.gravity = quilt::Vec3(0, 0, -9.81);
  quilt::BodyDesc block;
  block.name = "block";
  block.mesh.generated_box = true;
  block.mesh.box_size = quilt::Vec3(0.4, 0.2, 0.2);
  block.mesh.box_cells = {8, 4, 4};
  block.mesh.box_origin = quilt::Vec3(-0.2, -0.1, 0.0);
  block.method = quilt::BodyMethod::Multidomain;
  block.has_domains = true;
  block.partition.method = quilt::PartitionMethod::Planes;
  block.partition.planes = {Eigen::Vector4d(1.0, 0.0, 0.0, 0.0)};
  block.basis.modes = 12;
  block.material.youngs_modulus = 2e5;
  block.contact.friction = 0.6;
  scene.bodies.push_back(block);
  quilt::CreateOptions options;
  options.rigid_scenery = true;  // contact proxies on the block
  quilt::Warnings warnings;
  auto created = quilt::World::create(scene, warnings, options);
  if (!created.ok()) {
    std::fprintf(stderr, "error: %s\n", created.error().to_string().c_str());
    return 1;
  }
  quilt::World& world = *created.value();
  if (auto st = quilt::attach_bullet_world(world, bullet, quilt::BulletStepping::Game); !st.ok()) {
    std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
    return 1;
  }
  // The block rests on the game's ground and the boxes fall on it: quilt needs to know them.
  (void)quilt::adopt_bullet_body(world, ground, "ground");
  for (std::size_t i = 0; i < boxes.size(); ++i)
    if (auto r = quilt::adopt_bullet_body(world, *boxes[i], "box" + std::to_string(i)); !r.ok()) {
      std::fprintf(stderr, "error: %s\n", r.error().to_string().c_str());
      return 1;
    }

  for (int frame = 0; frame < frames; ++frame) {
    const quilt::StepStatus st = world.step();  // reactions applied to the game's boxes
    if (st.failed()) {
      std::fprintf(stderr, "frame %d: %s\n", frame, st.message.c_str());
      return 2;
    }
    bullet.stepSimulation(h, 0, h);  // the game's own step, right after quilt's
    if (frame % 45 == 0)
      std::printf("frame %3d  box0 z = %.4f m  block contacts %d\n", frame,
                  boxes[0]->getCenterOfMassPosition().z(), world.contact_count(world.body_ids()[0]));
  }
  // At rest on the 0.2 m block (sunk a little into it), not on the ground and not flying.
  double slowest = 0.0;
  bool on_block = true;
  for (const auto& b : boxes) {
    slowest = std::max(slowest, static_cast<double>(b->getLinearVelocity().length()));
    on_block = on_block && b->getCenterOfMassPosition().z() > 0.2;
  }
  std::printf("%d frames; boxes on the block: %s; fastest box %.4f m/s\n", frames, on_block ? "yes" : "no", slowest);
  for (auto& b : boxes) bullet.removeRigidBody(b.get());
  bullet.removeRigidBody(&ground);
  return on_block && slowest < 0.05 ? 0 : 3;
}
