// Output helpers shared by the `quilt bench` subcommands: CSV-safe text and gnuplot charts
// written so a failure never leaves a half-drawn PNG.
#pragma once
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "quilt/engine/io/atomic_file.hpp"

namespace quilt::cli {

/// `s` single-quoted for /bin/sh.
inline std::string shell_quote(const std::string& s) {
  std::string r = "'";
  for (char c : s) r += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return r + "'";
}

/// Commas, quotes and line breaks out of a message that goes into a CSV field; `empty` stands
/// for an empty one.
inline std::string csv_safe(std::string s, const char* empty = "") {
  for (char& c : s)
    if (c == ',' || c == '\n' || c == '\r' || c == '"') c = ';';
  return s.empty() ? std::string(empty) : s;
}

/// Fields of one line of a CSV the benches wrote (no quoting; a trailing comma is an empty field).
inline std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> fields;
  std::stringstream ss(line);
  for (std::string f; std::getline(ss, f, ',');) fields.push_back(f);
  if (!line.empty() && line.back() == ',') fields.emplace_back();
  return fields;
}

/// Runs a gnuplot script drawing into a temporary PNG that replaces `png` only on success.
inline bool draw_png(const std::string& png, int width, int height, const std::string& body) {
  const std::string tmp = png + ".tmp.png", gp = png + ".tmp.gp";
  const std::string script = "set terminal pngcairo size " + std::to_string(width) + "," + std::to_string(height) +
                             "\nset output '" + tmp + "'\n" + body + "\nunset output\n";
  if (!write_file_atomic(gp, script).ok()) return false;
  const std::string cmd = "gnuplot " + shell_quote(gp) + " >/dev/null 2>&1";
  const bool ok = std::system(cmd.c_str()) == 0 && std::filesystem::exists(tmp) &&
                  std::rename(tmp.c_str(), png.c_str()) == 0;
  std::remove(gp.c_str());
  if (!ok) std::remove(tmp.c_str());
  return ok;
}

}  // namespace quilt::cli
