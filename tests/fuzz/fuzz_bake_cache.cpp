// load_bake_cache_bytes on fuzzed bytes, with the key taken from the input (offset 12) and the
// trailing checksum made valid, so that mutations reach the per-domain parsing.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "fuzz_checksum.hpp"
#include "quilt/engine/io/bake_cache.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  if (bytes.size() >= 8) quilt::fuzz::set_checksum(bytes, bytes.size() - 8, bytes.size() - 8);
  auto bases = quilt::load_bake_cache_bytes(bytes, quilt::fuzz::u64_at(bytes, 12), "fuzz.qbake");
  // The loader promises that every basis it returns passes basis_data_problem.
  if (bases.ok())
    for (const auto& b : *bases)
      if (!quilt::basis_data_problem(b).empty()) std::abort();
  return 0;
}
