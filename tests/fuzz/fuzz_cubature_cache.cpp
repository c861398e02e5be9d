// load_cubature_cache_bytes on fuzzed bytes, with the key taken from the input (offset 12) and
// the trailing checksum made valid, so that mutations reach the rule parsing.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "fuzz_checksum.hpp"
#include "quilt/engine/io/cubature_cache.hpp"

namespace {

// The shapes the cubature code indexes by without checking again.
bool consistent(const std::vector<quilt::ElementRule>& rules) {
  for (const auto& r : rules) {
    if (r.weights.size() != static_cast<Eigen::Index>(r.elements.size())) return false;
    for (const auto& cw : r.component_weights)
      if (cw.size() != r.weights.size()) return false;
    for (int c : r.row_component)
      if (c < 0 || c >= static_cast<int>(r.component_weights.size())) return false;
    if (r.linear_correction.rows() != r.linear_correction.cols() || !r.linear_correction.allFinite()) return false;
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string bytes(reinterpret_cast<const char*>(data), size);
  if (bytes.size() >= 8) quilt::fuzz::set_checksum(bytes, bytes.size() - 8, bytes.size() - 8);
  auto cub = quilt::load_cubature_cache_bytes(bytes, quilt::fuzz::u64_at(bytes, 12), "fuzz.qcub");
  if (cub.ok() && (!consistent(cub->domain) || !consistent(cub->group))) std::abort();
  return 0;
}
