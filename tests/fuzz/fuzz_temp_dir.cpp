#include "fuzz_temp_dir.hpp"

#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <system_error>

namespace quilt::fuzz {
namespace {

namespace fs = std::filesystem;
constexpr std::string_view kPrefix = "quilt-fuzz-";

void remove_abandoned(const fs::path& tmp) {
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(tmp, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.compare(0, kPrefix.size(), kPrefix) != 0) continue;
    char* end = nullptr;
    const long pid = std::strtol(name.c_str() + kPrefix.size(), &end, 10);
    if (pid <= 0 || *end != '\0') continue;
    if (::kill(static_cast<pid_t>(pid), 0) != 0 && errno == ESRCH) fs::remove_all(entry.path(), ec);
  }
}

struct TempDir {
  fs::path path;
  TempDir() {
    const fs::path tmp = fs::temp_directory_path();
    remove_abandoned(tmp);
    path = tmp / (std::string(kPrefix) + std::to_string(::getpid()));
    std::error_code ec;
    fs::remove_all(path, ec);
    if (!fs::create_directories(path, ec)) {
      std::fprintf(stderr, "fuzz: cannot create %s: %s\n", path.c_str(), ec.message().c_str());
      std::abort();
    }
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

}  // namespace

const fs::path& temp_dir() {
  static const TempDir dir;
  return dir.path;
}

void write_file(const fs::path& path, std::string_view bytes) {
  // A new file, not the old one truncated: ext4 flushes a file truncated and rewritten to disk
  // when it is closed (auto_da_alloc), which made /tmp forty times slower than tmpfs.
  std::remove(path.c_str());
  std::FILE* f = std::fopen(path.c_str(), "wb");
  const bool ok = f && std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  if (!f || std::fclose(f) != 0 || !ok) {
    std::fprintf(stderr, "fuzz: cannot write %s\n", path.c_str());
    std::abort();
  }
}

}  // namespace quilt::fuzz
