// Binary caches and replays end in an FNV-1a checksum of what precedes it, and the caches carry
// a key: inputs the fuzzer mutates would otherwise never get past either check. The readers
// promise to refuse hostile files whose checksum is valid, and that is what these make.
#pragma once
#include <cstdint>
#include <cstring>
#include <string>

#include "quilt/engine/util/hash.hpp"

namespace quilt::fuzz {

/// The u64 at `offset` (where both caches keep their key), 0 when the input is shorter.
inline std::uint64_t u64_at(const std::string& bytes, std::size_t offset) {
  std::uint64_t v = 0;
  if (bytes.size() >= offset + sizeof v) std::memcpy(&v, bytes.data() + offset, sizeof v);
  return v;
}

/// Overwrites the u64 at `checksum_at` with the FNV-1a of the bytes before `covered_end`.
inline void set_checksum(std::string& bytes, std::size_t covered_end, std::size_t checksum_at) {
  if (covered_end > bytes.size() || checksum_at + 8 > bytes.size()) return;
  const std::uint64_t h = Hasher().bytes(bytes.data(), covered_end).digest();
  std::memcpy(bytes.data() + checksum_at, &h, sizeof h);
}

}  // namespace quilt::fuzz
