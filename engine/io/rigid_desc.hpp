// RigidDesc: one `[[rigid]]` entry of a scene (Bullet scenery or a dynamic rigid body), as
// parsed and validated by engine/io/scene_toml.cpp. Plain data.
#pragma once
#include <string>

#include "quilt/engine/math/types.hpp"

namespace quilt {

enum class RigidShape { Plane, Box, Sphere, Capsule, Mesh };

struct RigidDesc {
  std::string name;                    ///< unique among rigid entries
  RigidShape shape = RigidShape::Box;
  Vec3 normal = Vec3::UnitZ();         ///< plane: unit normal (normalised by the parser)
  double offset = 0.0;                 ///< plane: points p with normal·p = offset, m
  Vec3 half_extents = Vec3::Constant(0.5);  ///< box, m
  double radius = 0.5;                 ///< sphere, capsule, m
  double height = 1.0;                 ///< capsule: length of the cylinder part along local z, m
  std::string mesh;                    ///< mesh: resolved path of a triangle surface (assimp)
  Vec3 position = Vec3::Zero();        ///< m (ignored for planes)
  Vec3 rotation_deg = Vec3::Zero();    ///< XYZ Euler angles, degrees: R = Rz·Ry·Rx
  double mass = 0.0;                   ///< kg; 0: static (planes and meshes are always static)
  /// Moved by the program (a paddle, an animated platform): mass 0, starts with `velocity`
  /// and `angular_velocity`, changed through World::move_kinematic.
  bool kinematic = false;
  double friction = 0.5;               ///< Coulomb coefficient
  double restitution = 0.0;
  Vec3 velocity = Vec3::Zero();        ///< m/s, dynamic and kinematic bodies
  Vec3 angular_velocity = Vec3::Zero();  ///< rad/s, dynamic and kinematic bodies
};

}  // namespace quilt
