#include "quilt/engine/io/cubature_cache.hpp"

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/util/hash.hpp"

namespace quilt {
namespace {

constexpr char kMagic[8] = {'Q', 'U', 'I', 'L', 'T', 'C', 'U', 'B'};

template <class T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

void put_rules(std::string& out, const std::vector<ElementRule>& rules) {
  put(out, static_cast<std::uint32_t>(rules.size()));
  for (const auto& r : rules) {
    put(out, static_cast<std::uint32_t>(r.elements.size()));
    for (int e : r.elements) put(out, static_cast<std::int32_t>(e));
    for (Eigen::Index i = 0; i < r.weights.size(); ++i) put(out, r.weights[i]);
    put(out, r.training_error);
    put(out, static_cast<std::uint32_t>(r.component_weights.size()));
    for (const VecX& cw : r.component_weights)
      for (Eigen::Index i = 0; i < cw.size(); ++i) put(out, cw[i]);
    put(out, static_cast<std::uint32_t>(r.row_component.size()));
    for (int c : r.row_component) put(out, static_cast<std::int32_t>(c));
    put(out, static_cast<std::uint32_t>(r.linear_correction.rows()));  // square
    for (Eigen::Index i = 0; i < r.linear_correction.size(); ++i) put(out, r.linear_correction.data()[i]);
  }
}

struct Reader {
  const std::string& s;
  std::size_t pos = 0;
  template <class T>
  bool get(T& v) {
    if (pos + sizeof(T) > s.size()) return false;
    std::memcpy(&v, s.data() + pos, sizeof(T));
    pos += sizeof(T);
    return true;
  }
  std::size_t left() const { return s.size() - pos; }
  // Every declared count must fit the bytes left before anything is allocated for it: a
  // valid checksum proves no accident, not good intent.
  bool rules(std::vector<ElementRule>& out) {
    std::uint32_t count;
    if (!get(count) || count > left() / 24) return false;  // a rule takes at least 24 bytes
    out.resize(count);
    for (auto& r : out) {
      std::uint32_t n;
      if (!get(n) || n > left() / 12) return false;  // an element: index and weight
      r.elements.resize(n);
      r.weights.resize(n);
      for (auto& e : r.elements) {
        std::int32_t v;
        if (!get(v) || v < 0) return false;
        e = v;
      }
      for (std::uint32_t i = 0; i < n; ++i)
        if (!get(r.weights[i]) || !(r.weights[i] >= 0.0) || !std::isfinite(r.weights[i])) return false;
      if (!get(r.training_error)) return false;
      std::uint32_t sets, rows;
      // Weight sets: one per owner plus the rigid rows', so a handful.
      if (!get(sets) || sets > 1024 || (n > 0 && sets > left() / (8 * static_cast<std::size_t>(n)))) return false;
      r.component_weights.assign(sets, VecX(n));
      for (auto& cw : r.component_weights)
        for (std::uint32_t i = 0; i < n; ++i)
          if (!get(cw[i]) || !(cw[i] >= 0.0) || !std::isfinite(cw[i])) return false;
      if (!get(rows) || rows > left() / 4) return false;
      r.row_component.resize(rows);
      for (auto& c : r.row_component) {
        std::int32_t v;
        if (!get(v) || v < 0 || v >= static_cast<std::int32_t>(sets)) return false;
        c = v;
      }
      std::uint32_t order;
      if (!get(order) || order > 4096 || static_cast<std::size_t>(order) * order > left() / 8) return false;
      r.linear_correction.resize(order, order);
      for (Eigen::Index i = 0; i < r.linear_correction.size(); ++i)
        if (!get(r.linear_correction.data()[i]) || !std::isfinite(r.linear_correction.data()[i])) return false;
    }
    return true;
  }
};

}  // namespace

std::string cubature_cache_bytes(std::uint64_t key, const CubatureData& data) {
  std::string out(kMagic, 8);
  put(out, kCubatureFormatVersion);
  put(out, key);
  put(out, data.training_seconds);
  put(out, data.optimization_seconds);
  put_rules(out, data.domain);
  put_rules(out, data.group);
  put(out, Hasher().bytes(out.data(), out.size()).digest());
  return out;
}

Status save_cubature_cache(const std::string& path, std::uint64_t key, const CubatureData& data) {
  return write_file_atomic(path, cubature_cache_bytes(key, data));
}

Result<CubatureData> load_cubature_cache(const std::string& path, std::uint64_t key) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{path, 0, "", "no cached cubature"};
  std::stringstream ss;
  ss << in.rdbuf();
  return load_cubature_cache_bytes(ss.str(), key, path);
}

Result<CubatureData> load_cubature_cache_bytes(const std::string& s, std::uint64_t key, const std::string& path) {
  auto bad = [&](const std::string& why) { return Error{path, 0, "", why}; };
  if (s.size() < 8 + 4 + 8 + 16 + 8 || std::memcmp(s.data(), kMagic, 8) != 0)
    return bad("not a quilt cubature file (or truncated)");
  std::uint64_t stored;
  std::memcpy(&stored, s.data() + s.size() - 8, 8);
  if (Hasher().bytes(s.data(), s.size() - 8).digest() != stored)
    return bad("cubature file is truncated or corrupt (checksum mismatch)");
  Reader r{s, 8};
  std::uint32_t version;
  std::uint64_t file_key;
  CubatureData data;
  r.get(version);
  r.get(file_key);
  if (version != kCubatureFormatVersion)
    return bad("cubature format version " + std::to_string(version) + ", expected " + std::to_string(kCubatureFormatVersion));
  if (file_key != key) return bad("cubature is stale (bases, mesh or cubature settings changed)");
  if (!r.get(data.training_seconds) || !r.get(data.optimization_seconds) || !r.rules(data.domain) ||
      !r.rules(data.group) || r.pos != s.size() - 8)
    return bad("cubature file is malformed");
  return data;
}

}  // namespace quilt
