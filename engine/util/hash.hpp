// 64-bit FNV-1a content hashing for bake cache keys and replay checksums. Not cryptographic:
// it detects stale inputs and corrupted files, not adversaries.
#pragma once
#include <cstdint>
#include <cstring>
#include <string_view>
#include <vector>

#include "quilt/engine/math/types.hpp"

namespace quilt {

class Hasher {
 public:
  Hasher& bytes(const void* data, std::size_t size) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (std::size_t i = 0; i < size; ++i) {
      h_ ^= p[i];
      h_ *= 0x100000001b3ull;
    }
    return *this;
  }
  template <class T>
  Hasher& value(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    return bytes(&v, sizeof(T));
  }
  Hasher& string(std::string_view s) {
    value(s.size());
    return bytes(s.data(), s.size());
  }
  template <class Derived>
  Hasher& matrix(const Eigen::DenseBase<Derived>& m) {
    value(m.rows()).value(m.cols());
    for (Eigen::Index j = 0; j < m.cols(); ++j)
      for (Eigen::Index i = 0; i < m.rows(); ++i) value(m(i, j));
    return *this;
  }
  template <class T>
  Hasher& vector(const std::vector<T>& v) {
    value(v.size());
    if (!v.empty()) bytes(v.data(), v.size() * sizeof(T));
    return *this;
  }
  std::uint64_t digest() const { return h_; }

 private:
  std::uint64_t h_ = 0xcbf29ce484222325ull;
};

}  // namespace quilt
