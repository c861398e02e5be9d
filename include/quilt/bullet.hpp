// quilt inside a game's own Bullet world (link quilt::bullet, which brings quilt's
// double-precision Bullet: BT_USE_DOUBLE_PRECISION). Instead of owning a btDiscreteDynamicsWorld,
// a World can work in the game's: the game keeps its ground, boxes and constraints, lends
// quilt the bodies that deformable bodies touch, and chooses who steps the Bullet world.
//
//   quilt::CreateOptions o;  o.rigid_scenery = true;        // bodies get contact proxies
//   auto world = quilt::World::create(scene, warnings, o);
//   quilt::attach_bullet_world(*world, game_world, quilt::BulletStepping::Game);
//   quilt::RigidId ground = quilt::adopt_bullet_body(*world, *game_ground, "ground").value();
//   each frame: world->step(); game_world.stepSimulation(h, 0, h);
//
// With BulletStepping::Game, quilt applies its contact reactions to the Bullet bodies during its
// step and does not step the Bullet world; the game steps it right after with
// stepSimulation(h, 0, h), which is what quilt does itself with BulletStepping::Quilt or when it
// owns its world, so the three give the same result bit for bit when the bodies are the same.
// The Bullet world and the adopted bodies must outlive the quilt World.
#pragma once
#include <btBulletDynamicsCommon.h>

#include <cstddef>
#include <string>

#include "quilt/world.hpp"

namespace quilt {

enum class BulletStepping {
  Quilt,  ///< World::step() applies the reactions and steps the Bullet world once (h)
  Game,   ///< World::step() applies the reactions; the game calls stepSimulation(h, 0, h)
};

namespace detail {
Status attach_bullet_world(World& world, void* bullet_world, std::size_t scalar_bytes, BulletStepping stepping);
Result<RigidId> adopt_bullet_body(World& world, void* body, std::size_t scalar_bytes, const std::string& name);
}  // namespace detail

/// Makes `bullet` this World's rigid world. Refused when the World owns rigid bodies already,
/// was created without CreateOptions::rigid_scenery, when the Bullet world's gravity is not
/// the World's, or when the game's Bullet is built with another btScalar than quilt's (double).
inline Status attach_bullet_world(World& world, btDiscreteDynamicsWorld& bullet, BulletStepping stepping) {
  return detail::attach_bullet_world(world, &bullet, sizeof(btScalar), stepping);
}

/// Lets a body of the game's world take part in contact (box, sphere, capsule along z, static
/// plane at the identity transform): quilt reads its shape, mass, pose and velocity each step
/// and applies its reactions; the body stays the game's. Returns its RigidId.
inline Result<RigidId> adopt_bullet_body(World& world, btRigidBody& body, const std::string& name) {
  return detail::adopt_bullet_body(world, &body, sizeof(btScalar), name);
}

}  // namespace quilt
