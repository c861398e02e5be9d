// Scheduler: the ordered list of step systems, the reads-before-writes check, and per-system
// timing statistics printed as the schedule table (STYLE §3, paper Table 3).
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "quilt/engine/error.hpp"
#include "quilt/engine/schedule/system.hpp"
#include "quilt/engine/step_status.hpp"

namespace quilt {

/// Timing summary of one system since the last reset_timings().
struct SystemTiming {
  std::string name;
  std::string reads, writes;  ///< component names, comma-separated, declaration order
  std::string stage;          ///< Table 3 column (System::stage)
  double last_ms = 0;         ///< duration of the most recent run [ms]
  double mean_ms = 0;         ///< mean over all `count` runs [ms]
  double median_ms = 0;       ///< median over the last Scheduler::kTimingWindow runs [ms]
  std::int64_t count = 0;     ///< runs since the last reset
};

/// Runs systems in the order they were added. The order is never inferred: the caller's list
/// of add() calls (systems/pipeline.cpp) is the one place it is written.
/// Not thread-safe; systems run one after another on the calling thread.
class Scheduler {
 public:
  /// Number of most recent samples the median is taken over, per system.
  static constexpr std::size_t kTimingWindow = 1024;

  Scheduler() = default;
  Scheduler(const Scheduler&) = delete;
  Scheduler& operator=(const Scheduler&) = delete;
  Scheduler(Scheduler&&) noexcept = default;
  Scheduler& operator=(Scheduler&&) noexcept = default;
  ~Scheduler() = default;

  /// Appends a SystemAdapter<S> built from args; returns the wrapped S (stable address).
  template <class S, class... Args>
  S& add(Args&&... args) {
    auto adapter = std::make_unique<SystemAdapter<S>>(std::forward<Args>(args)...);
    S& s = adapter->get();
    add(std::move(adapter));
    return s;
  }
  /// Appends a system (must not be null).
  void add(std::unique_ptr<System> system);

  /// Checks that every component a system reads is written by a scene loader
  /// (`provided_by_loaders`) or by an earlier system. The Error names the first offending
  /// system and component.
  Status validate(const std::vector<ComponentId>& provided_by_loaders) const;

  /// Runs every system in order, timing each. Statuses are merged; the first failed() status
  /// stops the step (later systems are skipped and not timed) and its message is kept.
  StepStatus run_step(Registry& registry, const StepContext& ctx);

  void reset_timings();
  std::vector<SystemTiming> timings() const;
  /// Aligned text table: system | reads | writes | median ms | mean ms | share %, then a
  /// "total" row (sums of medians and means). Share is each median over the summed medians.
  std::string format_table() const;
  /// The paper's Table 3 breakdown: summed system medians per stage, in order of first
  /// appearance [ms].
  std::vector<std::pair<std::string, double>> stage_medians() const;
  /// stage_medians() as a text table with shares and a total row.
  std::string format_stage_table() const;

  std::size_t size() const { return entries_.size(); }
  /// i < size() (asserted).
  const System& system(std::size_t i) const;

 private:
  struct Samples {
    std::vector<double> ring;  // last kTimingWindow durations [ms], oldest overwritten
    std::size_t next = 0;      // ring slot written next once the ring is full
    std::int64_t count = 0;
    double sum_ms = 0;
    double last_ms = 0;
    void add(double ms);
  };
  struct Entry {
    std::unique_ptr<System> system;
    Samples samples;
  };

  std::vector<Entry> entries_;
};

}  // namespace quilt
