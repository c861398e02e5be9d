#include "quilt/engine/io/atomic_file.hpp"

#include <cstdio>
#include <filesystem>
#include <fstream>

namespace quilt {

Status write_file_atomic(const std::string& path, const std::string& contents) {
  const std::string tmp = path + ".tmp";
  std::error_code dir_ec;
  const auto parent = std::filesystem::path(path).parent_path();
  if (!parent.empty()) std::filesystem::create_directories(parent, dir_ec);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) return Error{path, 0, "", "cannot open for writing"};
    out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    out.flush();
    if (!out) {
      out.close();
      std::remove(tmp.c_str());
      return Error{path, 0, "", "write failed (disk full?)"};
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    return Error{path, 0, "", "cannot rename temporary file: " + ec.message()};
  }
  return Ok{};
}

}  // namespace quilt
