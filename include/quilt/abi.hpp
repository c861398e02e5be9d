// The layout of quilt's public value types, as the library was compiled and as the including
// program compiles them. They must agree: a game built with other -march or Eigen settings
// than the library would otherwise free Eigen memory with the wrong allocator or read fields
// at the wrong offsets. The package exports the Eigen alignment settings that make them agree;
// check_abi() is how a program (and tests/package) confirms it.
#pragma once
#include <cstddef>
#include <string>

#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/world_settings.hpp"
#include "quilt/world_state.hpp"

namespace quilt {

struct AbiLayout {
  std::size_t vec3 = 0, mat3 = 0, quaternion = 0, domain_state = 0, body_state = 0,
              rigid_state = 0, world_state = 0, world_settings = 0, scene_desc = 0;
  std::size_t rigid_state_align = 0, quaternion_align = 0;
  int eigen_max_align = 0, eigen_max_static_align = 0, eigen_default_align = 0;
  bool operator==(const AbiLayout&) const = default;
};

/// The layout compiled into the library.
AbiLayout library_abi_layout();

/// The layout as the including translation unit sees it.
inline AbiLayout caller_abi_layout() {
  AbiLayout a;
  a.vec3 = sizeof(Vec3);
  a.mat3 = sizeof(Mat3);
  a.quaternion = sizeof(Eigen::Quaterniond);
  a.domain_state = sizeof(DomainStateRecord);
  a.body_state = sizeof(BodyStateRecord);
  a.rigid_state = sizeof(RigidStateRecord);
  a.world_state = sizeof(WorldState);
  a.world_settings = sizeof(WorldSettings);
  a.scene_desc = sizeof(SceneDesc);
  a.rigid_state_align = alignof(RigidStateRecord);
  a.quaternion_align = alignof(Eigen::Quaterniond);
  a.eigen_max_align = EIGEN_MAX_ALIGN_BYTES;
  a.eigen_max_static_align = EIGEN_MAX_STATIC_ALIGN_BYTES;
  a.eigen_default_align = EIGEN_DEFAULT_ALIGN_BYTES;
  return a;
}

/// Empty when the caller's layout matches the library's, else what differs.
inline std::string check_abi() {
  const AbiLayout lib = library_abi_layout(), me = caller_abi_layout();
  if (lib == me) return {};
  auto field = [](const char* name, std::size_t a, std::size_t b) {
    return a == b ? std::string() : std::string(name) + " " + std::to_string(a) + " in quilt, " + std::to_string(b) + " here; ";
  };
  return "quilt ABI mismatch (build the program with quilt's exported compile definitions): " +
         field("sizeof(Vec3)", lib.vec3, me.vec3) + field("sizeof(Mat3)", lib.mat3, me.mat3) +
         field("sizeof(Quaterniond)", lib.quaternion, me.quaternion) +
         field("sizeof(DomainStateRecord)", lib.domain_state, me.domain_state) +
         field("sizeof(BodyStateRecord)", lib.body_state, me.body_state) +
         field("sizeof(RigidStateRecord)", lib.rigid_state, me.rigid_state) +
         field("sizeof(WorldState)", lib.world_state, me.world_state) +
         field("sizeof(WorldSettings)", lib.world_settings, me.world_settings) +
         field("sizeof(SceneDesc)", lib.scene_desc, me.scene_desc) +
         field("alignof(RigidStateRecord)", lib.rigid_state_align, me.rigid_state_align) +
         field("alignof(Quaterniond)", lib.quaternion_align, me.quaternion_align) +
         field("EIGEN_MAX_ALIGN_BYTES", static_cast<std::size_t>(lib.eigen_max_align), static_cast<std::size_t>(me.eigen_max_align)) +
         field("EIGEN_MAX_STATIC_ALIGN_BYTES", static_cast<std::size_t>(lib.eigen_max_static_align), static_cast<std::size_t>(me.eigen_max_static_align)) +
         field("EIGEN_DEFAULT_ALIGN_BYTES", static_cast<std::size_t>(lib.eigen_default_align), static_cast<std::size_t>(me.eigen_default_align));
}

}  // namespace quilt
