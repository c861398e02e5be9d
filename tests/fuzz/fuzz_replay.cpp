// read_replay on fuzzed files, their checksum made valid (the last 8 bytes: FNV-1a of all but
// the 20-byte footer) so that mutations reach the header and frame parsing.
#include <cstdint>
#include <string>

#include "fuzz_checksum.hpp"
#include "fuzz_temp_dir.hpp"
#include "quilt/engine/io/replay_file.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  constexpr std::size_t kFooter = 4 + 8 + 8;  // "QEND", frame count, checksum
  std::string bytes(reinterpret_cast<const char*>(data), size);
  if (bytes.size() >= kFooter) quilt::fuzz::set_checksum(bytes, bytes.size() - kFooter, bytes.size() - 8);
  static const std::string path = (quilt::fuzz::temp_dir() / "in.qrp").string();
  quilt::fuzz::write_file(path, bytes);
  (void)quilt::read_replay(path);
  return 0;
}
