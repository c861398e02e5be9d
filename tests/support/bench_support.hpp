// Tests of the `quilt bench` subcommands: a fixture running the built program in a scratch
// folder, and the CSV files the benches write read back as a header and rows of fields (the
// benches write no quoting: text fields are made CSV-safe).
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt::test {

/// A CSV file as a header and rows of fields (no quoting: the benches write none).
struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  int column(const std::string& name) const {
    for (std::size_t i = 0; i < header.size(); ++i)
      if (header[i] == name) return static_cast<int>(i);
    return -1;
  }
  double number(std::size_t row, const std::string& name) const {
    const int c = column(name);
    if (c < 0 || static_cast<std::size_t>(c) >= rows[row].size() || rows[row][static_cast<std::size_t>(c)].empty())
      return std::nan("");
    return std::strtod(rows[row][static_cast<std::size_t>(c)].c_str(), nullptr);
  }
  const std::string& text(std::size_t row, const std::string& name) const {
    return rows[row][static_cast<std::size_t>(column(name))];
  }
};

inline std::vector<std::string> split_csv_line(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string field;
  while (std::getline(ss, field, ',')) out.push_back(field);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

inline Csv read_csv(const std::string& path) {
  Csv csv;
  std::stringstream ss(read_file(path));
  std::string line;
  if (std::getline(ss, line)) csv.header = split_csv_line(line);
  while (std::getline(ss, line))
    if (!line.empty()) csv.rows.push_back(split_csv_line(line));
  return csv;
}

/// The header starts with these columns, and every row has as many fields as the header.
inline void expect_columns(const Csv& csv, const std::vector<std::string>& first, const std::string& name) {
  ASSERT_GE(csv.header.size(), first.size()) << name;
  for (std::size_t i = 0; i < first.size(); ++i) EXPECT_EQ(csv.header[i], first[i]) << name << " column " << i;
  for (std::size_t r = 0; r < csv.rows.size(); ++r)
    EXPECT_EQ(csv.rows[r].size(), csv.header.size()) << name << " row " << r;
}

inline bool have_gnuplot() { return std::system("command -v gnuplot >/dev/null 2>&1") == 0; }

/// Runs `quilt` from a per-test scratch folder `<suite>/<test name>`; `out_` is its `out`
/// subfolder, removed before each test.
class BenchCommandTest : public ::testing::Test {
 protected:
  explicit BenchCommandTest(std::string suite) : suite_(std::move(suite)) {}
  void SetUp() override {
    ASSERT_FALSE(binary_dir().empty()) << "QUILT_BINARY_DIR is not set";
    ASSERT_TRUE(std::filesystem::exists(binary_dir() + "/quilt")) << binary_dir() << "/quilt not built";
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = scratch_dir(suite_ + "/" + info->name());
    out_ = (std::filesystem::path(dir_) / "out").string();
    std::filesystem::remove_all(out_);
  }
  ProcResult quilt(const std::string& args) {
    return run_program(binary_dir() + "/quilt", args, dir_, "OMP_WAIT_POLICY=passive");
  }
  /// 0 with gnuplot; 4 (an output failed) without it, the CSVs still written.
  int expected_code() const { return have_gnuplot() ? 0 : 4; }
  std::string suite_, dir_, out_;
};

}  // namespace quilt::test
