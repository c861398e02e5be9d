// parse_scene on fuzzed text. Input: the scene, then optionally '\0' and '\n'-separated
// --set strings (key=value).
#include <cstdint>
#include <sstream>
#include <string>
#include <system_error>
#include <vector>

#include "fuzz_temp_dir.hpp"
#include "quilt/engine/io/scene_toml.hpp"

namespace {

// The scene is named as if it sat in TMP/scenes/ beside a link to the repository's meshes, so
// the asset scenes' "../meshes/..." paths exist and parsing goes on past the body's mesh.
const std::string& scene_name() {
  static const std::string name = [] {
    const auto& dir = quilt::fuzz::temp_dir();
    std::error_code ec;
    std::filesystem::create_directories(dir / "scenes", ec);
    std::filesystem::create_directory_symlink(QUILT_SOURCE_DIR "/assets/meshes", dir / "meshes", ec);
    return (dir / "scenes" / "fuzz.toml").string();
  }();
  return name;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string input(reinterpret_cast<const char*>(data), size);
  const std::size_t split = input.find('\0');
  std::vector<std::string> overrides;
  if (split != std::string::npos) {
    std::istringstream sets(input.substr(split + 1));
    for (std::string s; std::getline(sets, s, '\n');) overrides.push_back(s);
  }
  (void)quilt::parse_scene(input.substr(0, split), scene_name(), overrides);
  return 0;
}
