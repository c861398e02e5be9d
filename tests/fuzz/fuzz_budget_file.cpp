// load_budget_file_bytes on fuzzed bytes, with the key taken from the input (offset 12) and
// the trailing checksum made valid, so that mutations reach the field checks. A choice it
// returns must hold what the body's build relies on: counts and values in their ranges.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>

#include "fuzz_checksum.hpp"
#include "quilt/engine/io/budget_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  if (bytes.size() >= 8) quilt::fuzz::set_checksum(bytes, bytes.size() - 8, bytes.size() - 8);
  auto c = quilt::load_budget_file_bytes(bytes, quilt::fuzz::u64_at(bytes, 12), "fuzz.qbudget");
  if (!c.ok()) return 0;
  if (c->modes.empty() || c->modes.size() > 1000 || c->linear_modes < 1 || c->newton_iterations < 1 ||
      !(c->cubature_tolerance >= 0.0 && c->cubature_tolerance < 1.0) || !std::isfinite(c->predicted_error))
    std::abort();
  for (int m : c->modes)
    if (m < 0 || m > 200) std::abort();
  return 0;
}
