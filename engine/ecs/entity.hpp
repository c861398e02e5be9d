// Entity handles: a 32-bit index into the registry's slot table plus a 32-bit generation
// (STYLE §3, Box2D ids). Generations start at 1, so a zero generation means "null".
#pragma once
#include <cstddef>
#include <cstdint>
#include <functional>

namespace quilt {

/// A handle, not an owner: copying it is free and it may outlive the entity it names. The
/// registry bumps an index's generation when the entity is destroyed, so a stale handle is
/// detected by a generation mismatch rather than silently aliasing the next occupant.
struct Entity {
  std::uint32_t index = 0;
  std::uint32_t generation = 0;  ///< 0 = null; live entities have generation >= 1

  bool is_null() const { return generation == 0; }
  friend bool operator==(Entity, Entity) = default;
};

inline constexpr Entity kNullEntity{};

}  // namespace quilt

/// Lets Entity key unordered containers (e.g. per-body caches outside the registry).
template <>
struct std::hash<quilt::Entity> {
  std::size_t operator()(quilt::Entity e) const noexcept {
    return std::hash<std::uint64_t>{}((std::uint64_t{e.generation} << 32) | e.index);
  }
};
