#include "quilt/engine/io/bake_cache.hpp"

#include <cstring>
#include <fstream>
#include <sstream>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/util/hash.hpp"

namespace quilt {
namespace {

constexpr char kMagic[8] = {'Q', 'U', 'I', 'L', 'T', 'B', 'A', 'K'};

template <class T>
void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}
void put_doubles(std::string& out, const double* p, std::size_t n) {
  out.append(reinterpret_cast<const char*>(p), n * sizeof(double));
}

class Reader {
 public:
  explicit Reader(const std::string& s) : s_(s) {}
  template <class T>
  bool get(T& v) {
    if (pos_ + sizeof(T) > s_.size()) return false;
    std::memcpy(&v, s_.data() + pos_, sizeof(T));
    pos_ += sizeof(T);
    return true;
  }
  bool get_doubles(double* p, std::size_t n) {
    if (n > (s_.size() - pos_) / sizeof(double)) return false;
    if (n == 0) return true;  // an empty Eigen vector's data() is null, which memcpy may not be given
    std::memcpy(p, s_.data() + pos_, n * sizeof(double));
    pos_ += n * sizeof(double);
    return true;
  }
  std::size_t pos() const { return pos_; }
  std::size_t left() const { return s_.size() - pos_; }

 private:
  const std::string& s_;
  std::size_t pos_ = 0;
};

}  // namespace

std::string basis_data_problem(const BasisData& b) {
  // Zero columns is a rigid domain.
  if (b.U.rows() < 3 || b.U.rows() % 3 != 0 || b.U.cols() > b.U.rows())
    return "basis is " + std::to_string(b.U.rows()) + " x " + std::to_string(b.U.cols()) +
           " (expected 3n rows and 0..3n modes)";
  if (!b.U.allFinite()) return "basis holds non-finite values";
  for (Eigen::Index k = 0; k < b.U.cols(); ++k)
    if (!(b.U.col(k).squaredNorm() > 0.0)) return "mode " + std::to_string(k) + " is zero";
  if (b.frequencies_hz.size() != 0 && b.frequencies_hz.size() != b.U.cols())
    return std::to_string(b.frequencies_hz.size()) + " frequencies for " + std::to_string(b.U.cols()) + " modes";
  if (!b.frequencies_hz.allFinite() || (b.frequencies_hz.array() < 0.0).any())
    return "frequencies are not finite and non-negative";
  if (!b.pool_singular_values.allFinite() || (b.pool_singular_values.array() < 0.0).any())
    return "pool singular values are not finite and non-negative";
  return {};
}

std::string bake_cache_bytes(std::uint64_t key, const std::vector<BasisData>& bases) {
  std::string out(kMagic, 8);
  put(out, kBakeFormatVersion);
  put(out, key);
  put(out, static_cast<std::uint32_t>(bases.size()));
  for (const auto& b : bases) {
    put(out, static_cast<std::uint32_t>(b.U.rows()));
    put(out, static_cast<std::uint32_t>(b.U.cols()));
    put_doubles(out, b.U.data(), static_cast<std::size_t>(b.U.size()));
    put(out, static_cast<std::uint32_t>(b.frequencies_hz.size()));
    put_doubles(out, b.frequencies_hz.data(), static_cast<std::size_t>(b.frequencies_hz.size()));
    put(out, static_cast<std::uint32_t>(b.pool_singular_values.size()));
    put_doubles(out, b.pool_singular_values.data(), static_cast<std::size_t>(b.pool_singular_values.size()));
  }
  put(out, Hasher().bytes(out.data(), out.size()).digest());
  return out;
}

Status save_bake_cache(const std::string& path, std::uint64_t key,
                       const std::vector<BasisData>& bases) {
  return write_file_atomic(path, bake_cache_bytes(key, bases));
}

Result<std::vector<BasisData>> load_bake_cache(const std::string& path, std::uint64_t key) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Error{path, 0, "", "no cached bake"};
  std::stringstream ss;
  ss << in.rdbuf();
  return load_bake_cache_bytes(ss.str(), key, path);
}

Result<std::vector<BasisData>> load_bake_cache_bytes(const std::string& s, std::uint64_t key,
                                                     const std::string& path) {
  auto bad = [&](const std::string& why) { return Error{path, 0, "", why}; };
  if (s.size() < 8 + 4 + 8 + 4 + 8 || std::memcmp(s.data(), kMagic, 8) != 0)
    return bad("not a quilt bake file (or truncated)");
  // Checksum first: nothing from a corrupt file is trusted.
  std::uint64_t stored;
  std::memcpy(&stored, s.data() + s.size() - 8, 8);
  if (Hasher().bytes(s.data(), s.size() - 8).digest() != stored)
    return bad("bake file is truncated or corrupt (checksum mismatch)");
  Reader r(s);
  char magic[8];
  for (char& c : magic) r.get(c);
  std::uint32_t version, count;
  std::uint64_t file_key;
  r.get(version);
  r.get(file_key);
  r.get(count);
  if (version != kBakeFormatVersion)
    return bad("bake format version " + std::to_string(version) + ", expected " + std::to_string(kBakeFormatVersion));
  if (file_key != key) return bad("bake is stale (mesh, partition, material or settings changed)");
  // A valid checksum proves no accident, not good intent: every count must fit the bytes left
  // before anything is allocated for it.
  if (count > r.left() / 16) return bad("bake file declares " + std::to_string(count) + " domains; it is too short");
  std::vector<BasisData> bases(count);
  for (std::size_t d = 0; d < bases.size(); ++d) {
    BasisData& b = bases[d];
    std::uint32_t rows, cols, nf, ns;
    if (!r.get(rows) || !r.get(cols)) return bad("bake file is truncated");
    if (static_cast<std::uint64_t>(rows) * cols > r.left() / sizeof(double)) return bad("bake file is truncated");
    b.U.resize(rows, cols);
    if (!r.get_doubles(b.U.data(), static_cast<std::size_t>(rows) * cols) || !r.get(nf) || nf > r.left() / sizeof(double))
      return bad("bake file is truncated");
    b.frequencies_hz.resize(nf);
    if (!r.get_doubles(b.frequencies_hz.data(), nf) || !r.get(ns) || ns > r.left() / sizeof(double))
      return bad("bake file is truncated");
    b.pool_singular_values.resize(ns);
    if (!r.get_doubles(b.pool_singular_values.data(), ns)) return bad("bake file is truncated");
    if (const std::string why = basis_data_problem(b); !why.empty())
      return bad("domain " + std::to_string(d) + ": " + why);
  }
  if (r.pos() != s.size() - 8) return bad("bake file has trailing data");
  return bases;
}

}  // namespace quilt
