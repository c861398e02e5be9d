#include "quilt/engine/io/atomic_file.hpp"

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

namespace quilt {

namespace fs = std::filesystem;

std::string temporary_path_for(const std::string& path) {
  return path + ".tmp." + std::to_string(static_cast<long>(::getpid()));
}

bool is_special_file(const std::string& path) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  return !ec && fs::exists(st) && !fs::is_regular_file(st) && !fs::is_directory(st);
}

std::string output_path_problem(const std::string& path) {
  if (path.empty()) return "empty output path";
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (!ec && fs::is_directory(st)) return "is a directory";
  return {};
}

std::string failed_output_path(const std::string& path) {
  const fs::path p(path);
  return (p.parent_path() / (p.stem().string() + ".failed" + p.extension().string())).string();
}

Status write_file_atomic(const std::string& path, const std::string& contents) {
  if (const std::string why = output_path_problem(path); !why.empty()) return Error{path, 0, "", "cannot write: " + why};
  if (is_special_file(path)) {
    std::ofstream out(path, std::ios::binary);
    if (out) out.write(contents.data(), static_cast<std::streamsize>(contents.size()));
    if (out) out.flush();
    if (!out) return Error{path, 0, "", "write failed (not a regular file; nothing renamed onto it)"};
    return Ok{};
  }
  const std::string tmp = temporary_path_for(path);
  std::error_code dir_ec;
  const auto parent = fs::path(path).parent_path();
  if (!parent.empty()) fs::create_directories(parent, dir_ec);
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
  fs::rename(tmp, path, ec);
  if (ec) {
    std::remove(tmp.c_str());
    return Error{path, 0, "", "cannot rename temporary file: " + ec.message()};
  }
  return Ok{};
}

}  // namespace quilt
