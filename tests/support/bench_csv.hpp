// The CSV files `quilt bench` writes, read back for tests: a header and rows of fields (the
// benches write no quoting: text fields are made CSV-safe).
#pragma once
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/process.hpp"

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

}  // namespace quilt::test
