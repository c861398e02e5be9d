// Bake cache: per-domain bases saved to a versioned binary file keyed by a content hash of
// everything they depend on (mesh, partition, material, pins, settings, format version).
// A file that is stale (other key), of another version, truncated or corrupt (checksum) is
// reported as an Error; the caller rebuilds and says why. Counts are checked against the
// file's size before allocating, and content against basis_data_problem(), so a hostile file
// with a valid checksum is refused too. Writes are atomic.
//
// Layout (little-endian): "QUILTBAK" | u32 version | u64 key | u32 domains |
//   per domain: u32 rows | u32 cols | rows·cols f64 (U, column-major) | u32 nf | nf f64 |
//               u32 ns | ns f64 | ... | u64 FNV-1a checksum of every preceding byte.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "quilt/components/basis.hpp"
#include "quilt/engine/error.hpp"

namespace quilt {

inline constexpr std::uint32_t kBakeFormatVersion = 1;

/// Empty when `b` is a usable basis (3n × r with 1 ≤ r ≤ 3n, finite, no zero mode, r
/// finite non-negative frequencies); else what is wrong. The loader applies it to every domain.
std::string basis_data_problem(const BasisData& b);

Status save_bake_cache(const std::string& path, std::uint64_t key,
                       const std::vector<BasisData>& bases);
/// The bytes save_bake_cache writes (for CreateOptions::bakes).
std::string bake_cache_bytes(std::uint64_t key, const std::vector<BasisData>& bases);

/// The bases, or an Error saying why the file cannot be trusted (missing, stale, corrupt).
Result<std::vector<BasisData>> load_bake_cache(const std::string& path, std::uint64_t key);
/// The same from a file's bytes held in memory (a game's asset pack); `name` is for messages.
Result<std::vector<BasisData>> load_bake_cache_bytes(const std::string& bytes, std::uint64_t key,
                                                     const std::string& name);

}  // namespace quilt
