// Error values for bad input (STYLE §4): Result<T> carries either a value or an Error naming
// the file, line and key at fault. The library never prints or exits; callers format errors.
#pragma once
#include <cstdio>
#include <cstdlib>
#include <optional>
#include <string>
#include <utility>
#include <variant>
#include <vector>

namespace quilt {

struct Error {
  std::string file;     ///< file at fault, empty if none
  int line = 0;         ///< 1-based line, 0 if unknown
  std::string key;      ///< dotted key path for scene files, empty if none
  std::string message;  ///< what is wrong, in words

  /// "file:line: key: message", omitting the parts that are empty.
  std::string to_string() const {
    std::string s;
    if (!file.empty()) s.append(file);
    if (line > 0) s.append(":").append(std::to_string(line));
    if (!s.empty()) s.append(": ");
    if (!key.empty()) s.append("'").append(key).append("': ");
    s.append(message);
    return s;
  }
};

/// Either a T or an Error. Cheap to move; check ok() before value().
template <class T>
class [[nodiscard]] Result {
 public:
  Result(T value) : v_(std::move(value)) {}
  Result(Error error) : v_(std::move(error)) {}
  bool ok() const { return v_.index() == 0; }
  explicit operator bool() const { return ok(); }
  T& value() & { return std::get<0>(v_); }
  const T& value() const& { return std::get<0>(v_); }
  T&& value() && { return std::get<0>(std::move(v_)); }
  const Error& error() const { return std::get<1>(v_); }
  T* operator->() { return &value(); }
  const T* operator->() const { return &value(); }
  T& operator*() & { return value(); }
  const T& operator*() const& { return value(); }

 private:
  std::variant<T, Error> v_;
};

/// Result without a value.
struct Ok {};
using Status = Result<Ok>;

/// Non-fatal messages collected while loading or stepping (reoriented tets, clamped
/// elements, ...). Tests fail on unexpected warnings (STYLE §6).
using Warnings = std::vector<std::string>;

// Programmer errors: active in Debug builds and with QUILT_ENABLE_ASSERTS.
using AssertHandler = void (*)(const char* expr, const char* msg, const char* file, int line);
inline AssertHandler& assert_handler() {
  static AssertHandler h = [](const char* expr, const char* msg, const char* file, int line) {
    std::fprintf(stderr, "quilt assertion failed: %s (%s) at %s:%d\n", expr, msg, file, line);
    std::abort();
  };
  return h;
}

}  // namespace quilt

#if !defined(NDEBUG) || defined(QUILT_ENABLE_ASSERTS)
#define QUILT_ASSERT(cond, msg) \
  ((cond) ? (void)0 : ::quilt::assert_handler()(#cond, msg, __FILE__, __LINE__))
#else
#define QUILT_ASSERT(cond, msg) ((void)0)
#endif
