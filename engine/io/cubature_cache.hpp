// Cubature cache: a body's cubature rules in a versioned binary file keyed by a content hash
// of what they depend on (the bases themselves, the mesh, material, pins, partition and the
// cubature settings). Stale, truncated or corrupt files are reported; the caller rebakes.
//
// Layout (little-endian): "QUILTCUB" | u32 version | u64 key | f64 training s | f64 opt. s |
//   u32 domain rules | rules | u32 group rules | rules | u64 FNV-1a checksum, where a rule is
//   u32 n | n i32 elements | n f64 weights | f64 training error | u32 sets | sets·n f64
//   component weights | u32 rows | rows i32 row components | u32 m | m·m f64 linear correction
//   (column-major; m = 0: none).
#pragma once
#include <cstdint>
#include <string>

#include "quilt/components/cubature.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

/// 3: non-uniform interface rules share one weight set over all rigid rows (f and τ together);
/// version-2 caches (separate f and τ sets) are rebuilt. 4: domain rules carry their exact
/// linear part's correction (ElementRule::linear_correction).
inline constexpr std::uint32_t kCubatureFormatVersion = 4;

/// The file's bytes (what save_cubature_cache writes), for CreateOptions::bakes.
std::string cubature_cache_bytes(std::uint64_t key, const CubatureData& data);
Status save_cubature_cache(const std::string& path, std::uint64_t key, const CubatureData& data);
Result<CubatureData> load_cubature_cache(const std::string& path, std::uint64_t key);
/// The same from a file's bytes held in memory (a game's asset pack); `name` is for messages.
Result<CubatureData> load_cubature_cache_bytes(const std::string& bytes, std::uint64_t key, const std::string& name);

}  // namespace quilt
