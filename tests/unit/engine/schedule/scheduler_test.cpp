// Scheduler: call order is run order, validate() catches reads without a writer, a failed
// status stops the step, and timings/table report every system.
#include "quilt/engine/schedule/scheduler.hpp"

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "quilt/engine/util/profile.hpp"

namespace quilt {
namespace {

struct Mesh {
  int n = 0;
};
struct Forces {
  double f = 0;
};
struct State {
  double q = 0;
};

using Log = std::vector<std::string>;

struct LoadForces {
  static constexpr std::string_view name = "load_forces";
  using reads = Reads<Mesh>;
  using writes = Writes<Forces>;
  explicit LoadForces(Log* log) : log(log) {}
  Log* log;
  StepStatus run(Access<reads, writes> registry, const StepContext&) {
    log->push_back("load_forces");
    registry.view<const Mesh, Forces>().each([](const Mesh& m, Forces& f) { f.f = m.n; });
    return {};
  }
};

struct Integrate {
  static constexpr std::string_view name = "integrate";
  using reads = Reads<Forces, State>;
  using writes = Writes<State>;
  explicit Integrate(Log* log) : log(log) {}
  Log* log;
  int runs = 0;
  void run(Access<reads, writes>, const StepContext& ctx) {  // void run() is accepted too
    ++runs;
    log->push_back("integrate@" + std::to_string(ctx.step_index));
  }
};

struct Failing {
  static constexpr std::string_view name = "failing";
  using writes = Writes<State>;  // no reads alias: reads nothing
  Log* log = nullptr;
  StepFlag flag = StepFlag::FactorizationFailed;
  std::string message = "factorize: not positive definite";
  StepStatus run(Access<Reads<>, writes>, const StepContext&) {
    log->push_back("failing");
    StepStatus s;
    s.set(flag);
    s.message = message;
    return s;
  }
};

struct Warn {
  static constexpr std::string_view name = "warn";
  StepStatus run(Access<Reads<>, Writes<>>, const StepContext&) {
    StepStatus s;
    s.set(StepFlag::NewtonNotConverged);
    s.message = "newton: 20 iterations";
    return s;
  }
};

// A hand-written System, for the unique_ptr overload.
class Manual final : public System {
 public:
  explicit Manual(Log* log) : log_(log) {}
  std::string_view name() const override { return "manual"; }
  std::vector<ComponentId> reads() const override { return {ComponentId::of<State>()}; }
  std::vector<ComponentId> writes() const override { return {}; }
  StepStatus run(Registry&, const StepContext&) override {
    log_->push_back("manual");
    return {};
  }

 private:
  Log* log_;
};

TEST(Scheduler, RunsInCallOrderAndExposesSystems) {
  Log log;
  Scheduler sched;
  LoadForces& lf = sched.add<LoadForces>(&log);
  Integrate& in = sched.add<Integrate>(&log);
  sched.add(std::make_unique<Manual>(&log));
  EXPECT_EQ(lf.log, &log);
  ASSERT_EQ(sched.size(), 3u);
  EXPECT_EQ(sched.system(0).name(), "load_forces");
  EXPECT_EQ(sched.system(1).name(), "integrate");
  EXPECT_EQ(sched.system(2).name(), "manual");
  ASSERT_EQ(sched.system(1).reads().size(), 2u);
  EXPECT_EQ(sched.system(1).reads()[0].name, "Forces");
  EXPECT_EQ(sched.system(1).writes()[0], ComponentId::of<State>());

  Registry reg;
  StepContext ctx{.h = 0.01, .step_index = 4, .time = 0.04};
  EXPECT_TRUE(sched.run_step(reg, ctx).ok());
  EXPECT_EQ(log, (Log{"load_forces", "integrate@4", "manual"}));
  EXPECT_EQ(in.runs, 1);
}

TEST(Scheduler, ValidateRejectsReaderWithoutWriter) {
  Log log;
  Scheduler sched;
  sched.add<LoadForces>(&log);
  sched.add<Integrate>(&log);
  // Mesh comes from nobody.
  const Status none = sched.validate({});
  ASSERT_FALSE(none.ok());
  EXPECT_NE(none.error().message.find("load_forces"), std::string::npos);
  EXPECT_NE(none.error().message.find("Mesh"), std::string::npos);

  // Mesh from the loader, but State is read by integrate before anyone writes it.
  const Status no_state = sched.validate({ComponentId::of<Mesh>()});
  ASSERT_FALSE(no_state.ok());
  EXPECT_NE(no_state.error().message.find("integrate"), std::string::npos);
  EXPECT_NE(no_state.error().message.find("State"), std::string::npos);

  // Loaders provide both; Forces comes from the earlier system.
  EXPECT_TRUE(sched.validate({ComponentId::of<Mesh>(), ComponentId::of<State>()}).ok());
}

TEST(Scheduler, ValidateNeedsAnEarlierWriterNotALaterOne) {
  Log log;
  Scheduler sched;
  sched.add<Integrate>(&log);  // reads Forces...
  sched.add<LoadForces>(&log);  // ...which is only written afterwards
  const Status s = sched.validate({ComponentId::of<Mesh>(), ComponentId::of<State>()});
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.error().message.find("integrate"), std::string::npos);
  EXPECT_NE(s.error().message.find("Forces"), std::string::npos);
}

TEST(Scheduler, StopsEarlyOnFailure) {
  Log log;
  Scheduler sched;
  sched.add<Warn>();
  sched.add<LoadForces>(&log);
  Failing& f = sched.add<Failing>();
  f.log = &log;
  Integrate& in = sched.add<Integrate>(&log);
  Registry reg;
  const StepStatus s = sched.run_step(reg, StepContext{});
  EXPECT_TRUE(s.failed());
  EXPECT_TRUE(s.has(StepFlag::FactorizationFailed));
  EXPECT_TRUE(s.has(StepFlag::NewtonNotConverged));  // earlier warnings are merged in
  EXPECT_EQ(s.message, "factorize: not positive definite");  // the failure's message wins
  EXPECT_EQ(log, (Log{"load_forces", "failing"}));
  EXPECT_EQ(in.runs, 0);
  const auto t = sched.timings();
  EXPECT_EQ(t[2].count, 1);
  EXPECT_EQ(t[3].count, 0);  // skipped systems are not timed

  // A failure without a message gets one naming the system.
  f.message.clear();
  EXPECT_NE(sched.run_step(reg, StepContext{}).message.find("failing"), std::string::npos);

  // Warnings alone do not stop the step.
  f.flag = StepFlag::ElementsClamped;
  const StepStatus w = sched.run_step(reg, StepContext{});
  EXPECT_TRUE(w.ok());
  EXPECT_EQ(in.runs, 1);
  EXPECT_EQ(w.message, "newton: 20 iterations");
}

TEST(Scheduler, TimingsAndTable) {
  Log log;
  Scheduler sched;
  sched.add<LoadForces>(&log);
  sched.add<Integrate>(&log);
  sched.add<Warn>();
  Registry reg;
  for (int i = 0; i < 5; ++i) {
    (void)sched.run_step(reg, StepContext{.h = 0.01, .step_index = i, .time = 0.01 * i});
  }
  const std::vector<SystemTiming> t = sched.timings();
  ASSERT_EQ(t.size(), 3u);
  for (const SystemTiming& s : t) {
    EXPECT_EQ(s.count, 5);
    EXPECT_GE(s.last_ms, 0.0);
    EXPECT_GE(s.median_ms, 0.0);
    EXPECT_GE(s.mean_ms, 0.0);
  }
  EXPECT_EQ(t[1].name, "integrate");
  EXPECT_EQ(t[1].reads, "Forces, State");
  EXPECT_EQ(t[1].writes, "State");
  EXPECT_EQ(t[2].reads, "");

  const std::string table = sched.format_table();
  for (const char* word : {"system", "reads", "writes", "median ms", "mean ms", "share %",
                           "load_forces", "integrate", "warn", "total", "Forces, State"}) {
    EXPECT_NE(table.find(word), std::string::npos) << word << "\n" << table;
  }
  // Aligned: the column separators sit at the same offsets on every row.
  std::vector<std::string> lines;
  for (std::size_t b = 0, e; b < table.size(); b = e + 1) {
    e = table.find('\n', b);
    lines.push_back(table.substr(b, e - b));
  }
  ASSERT_GE(lines.size(), 6u);
  const std::size_t bar = lines[0].find('|');
  for (const std::string& l : lines) {
    if (l.find('|') != std::string::npos) {
      EXPECT_EQ(l.find('|'), bar) << table;
    }
  }

  sched.reset_timings();
  for (const SystemTiming& s : sched.timings()) {
    EXPECT_EQ(s.count, 0);
    EXPECT_EQ(s.median_ms, 0.0);
  }
}

TEST(Scheduler, MedianWindowKeepsLastSamples) {
  Scheduler sched;
  sched.add<Warn>();
  Registry reg;
  for (std::size_t i = 0; i < Scheduler::kTimingWindow + 10; ++i) {
    (void)sched.run_step(reg, StepContext{});
  }
  EXPECT_EQ(sched.timings()[0].count, static_cast<std::int64_t>(Scheduler::kTimingWindow + 10));
}

TEST(Profile, MedianAndScopedTimer) {
  EXPECT_EQ(median({}), 0.0);
  EXPECT_EQ(median({3.0}), 3.0);
  EXPECT_EQ(median({5.0, 1.0, 3.0}), 3.0);
  EXPECT_EQ(median({4.0, 1.0, 3.0, 2.0}), 2.5);
  double ms = 1.0;
  { ScopedTimer t(ms); }
  EXPECT_GE(ms, 1.0);
}

}  // namespace
}  // namespace quilt
