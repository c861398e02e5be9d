// Lightweight wall-clock profiling: ScopedTimer accumulates a scope's duration into a double,
// and median() summarises samples (the statistic the schedule table and `quilt bench` report).
#pragma once
#include <algorithm>
#include <chrono>
#include <cstddef>
#include <vector>

namespace quilt {

/// Adds the elapsed wall time of its lifetime, in milliseconds, to `*out_ms` on destruction
/// (`+=`, so one accumulator can collect several scopes). Uses steady_clock (monotonic).
class ScopedTimer {
 public:
  explicit ScopedTimer(double& out_ms)
      : out_ms_(&out_ms), start_(std::chrono::steady_clock::now()) {}
  ScopedTimer(const ScopedTimer&) = delete;
  ScopedTimer& operator=(const ScopedTimer&) = delete;
  ~ScopedTimer() {
    *out_ms_ += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() -
                                                          start_)
                    .count();
  }

 private:
  double* out_ms_;
  std::chrono::steady_clock::time_point start_;
};

/// Median of the samples (mean of the two middle ones for an even count); 0 when empty.
/// Takes its argument by value because selection reorders it.
inline double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  const std::size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  const double upper = v[mid];
  if (v.size() % 2 == 1) return upper;
  // After nth_element everything before mid is <= upper; the lower middle is their maximum.
  const double lower = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

}  // namespace quilt
