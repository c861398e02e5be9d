#include "tests/support/test_meshes.hpp"

#include <cstdlib>
#include <filesystem>

namespace quilt::test {

std::optional<std::string> shared_mesh_path(const std::string& rel) {
  namespace fs = std::filesystem;
  const char* env = std::getenv("QUILT_SHARED_DIR");
  fs::path base = env ? fs::path(env) : fs::path(QUILT_SOURCE_DIR) / ".." / "shared";
  fs::path p = base / "data" / "meshes" / rel;
  if (fs::exists(p)) return p.string();
  return std::nullopt;
}

std::string scratch_dir(const std::string& name) {
  namespace fs = std::filesystem;
  const char* env = std::getenv("QUILT_BINARY_DIR");
  fs::path base = env ? fs::path(env) : fs::temp_directory_path();
  fs::path p = base / "test_scratch" / name;
  fs::create_directories(p);
  return p.string();
}

}  // namespace quilt::test
