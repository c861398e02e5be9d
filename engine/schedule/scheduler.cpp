// Scheduler: ordered execution, the reads-before-writes check, and the timing table.
#include "quilt/engine/schedule/scheduler.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>

#include "quilt/engine/util/profile.hpp"

namespace quilt {

namespace {

std::string join_names(const std::vector<ComponentId>& ids) {
  std::string s;
  for (const ComponentId& c : ids) {
    if (!s.empty()) s += ", ";
    s += c.name;
  }
  return s;
}

bool contains_id(const std::vector<ComponentId>& ids, const ComponentId& c) {
  return std::find(ids.begin(), ids.end(), c) != ids.end();
}

std::string format_ms(double v, int decimals) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  return buf;
}

}  // namespace

void Scheduler::Samples::add(double ms) {
  if (ring.size() < kTimingWindow) {
    if (ring.capacity() < kTimingWindow) ring.reserve(kTimingWindow);  // once: steps allocate nothing
    ring.push_back(ms);
  } else {
    ring[next] = ms;
    next = (next + 1) % kTimingWindow;
  }
  ++count;
  sum_ms += ms;
  last_ms = ms;
}

void Scheduler::add(std::unique_ptr<System> system) {
  QUILT_ASSERT(system != nullptr, "Scheduler::add: null system");
  entries_.push_back(Entry{std::move(system), Samples{}});
}

Status Scheduler::validate(const std::vector<ComponentId>& provided_by_loaders) const {
  std::vector<ComponentId> written = provided_by_loaders;
  for (const Entry& entry : entries_) {
    const System& s = *entry.system;
    // A read must be satisfied before this system runs, so its own writes are added only
    // after its reads are checked (a read-modify-write still needs an earlier writer).
    for (const ComponentId& r : s.reads()) {
      if (!contains_id(written, r)) {
        return Error{.file = {},
                     .line = 0,
                     .key = {},
                     .message = "system '" + std::string(s.name()) + "' reads component '" +
                                std::string(r.name) +
                                "' that no scene loader and no earlier system writes"};
      }
    }
    for (const ComponentId& w : s.writes()) {
      if (!contains_id(written, w)) written.push_back(w);
    }
  }
  return Ok{};
}

StepStatus Scheduler::run_step(Registry& registry, const StepContext& ctx) {
  StepStatus out;
  for (Entry& entry : entries_) {
    const auto t0 = std::chrono::steady_clock::now();
    StepStatus s = entry.system->run(registry, ctx);
    const auto t1 = std::chrono::steady_clock::now();
    entry.samples.add(std::chrono::duration<double, std::milli>(t1 - t0).count());

    if (s.failed() && s.message.empty()) {
      s.message = "system '" + std::string(entry.system->name()) + "' failed";
    }
    // The failure's message beats an earlier warning's: it is what the caller must act on.
    const bool first_failure = s.failed() && !out.failed();
    out.merge(s);
    if (first_failure) {
      out.message = s.message;
      break;
    }
  }
  return out;
}

void Scheduler::reset_timings() {
  for (Entry& entry : entries_) entry.samples = Samples{};
}

std::vector<SystemTiming> Scheduler::timings() const {
  std::vector<SystemTiming> out;
  out.reserve(entries_.size());
  for (const Entry& entry : entries_) {
    const Samples& smp = entry.samples;
    SystemTiming t;
    t.name = std::string(entry.system->name());
    t.reads = join_names(entry.system->reads());
    t.writes = join_names(entry.system->writes());
    t.stage = std::string(entry.system->stage());
    t.last_ms = smp.last_ms;
    t.mean_ms = smp.count > 0 ? smp.sum_ms / static_cast<double>(smp.count) : 0.0;
    t.median_ms = median(smp.ring);
    t.count = smp.count;
    out.push_back(std::move(t));
  }
  return out;
}

std::string Scheduler::format_table() const {
  const std::vector<SystemTiming> rows = timings();
  double total_median = 0, total_mean = 0;
  for (const SystemTiming& t : rows) {
    total_median += t.median_ms;
    total_mean += t.mean_ms;
  }
  auto share = [&](double median_ms) {
    return total_median > 0 ? 100.0 * median_ms / total_median : 0.0;
  };

  // Cells first, then widths, so every column lines up whatever the names' lengths.
  std::vector<std::vector<std::string>> cells;
  cells.push_back({"system", "reads", "writes", "median ms", "mean ms", "share %"});
  for (const SystemTiming& t : rows) {
    cells.push_back({t.name, t.reads.empty() ? "-" : t.reads, t.writes.empty() ? "-" : t.writes,
                     format_ms(t.median_ms, 3), format_ms(t.mean_ms, 3),
                     format_ms(share(t.median_ms), 1)});
  }
  cells.push_back({"total", "", "", format_ms(total_median, 3), format_ms(total_mean, 3),
                   format_ms(total_median > 0 ? 100.0 : 0.0, 1)});

  constexpr std::size_t kCols = 6;
  constexpr std::size_t kFirstNumeric = 3;  // numbers are right-aligned, text left-aligned
  std::size_t width[kCols] = {};
  for (const auto& row : cells) {
    for (std::size_t c = 0; c < kCols; ++c) width[c] = std::max(width[c], row[c].size());
  }
  auto rule = [&] {
    std::string s;
    for (std::size_t c = 0; c < kCols; ++c) {
      s += std::string(width[c] + 2, '-');
      if (c + 1 < kCols) s += '+';
    }
    return s + '\n';
  };
  auto line = [&](const std::vector<std::string>& row) {
    std::string s;
    for (std::size_t c = 0; c < kCols; ++c) {
      const std::string pad(width[c] - row[c].size(), ' ');
      s += ' ';
      s += c >= kFirstNumeric ? pad + row[c] : row[c] + pad;
      s += ' ';
      if (c + 1 < kCols) s += '|';
    }
    // Trailing blanks make diffs of saved tables noisy.
    while (!s.empty() && s.back() == ' ') s.pop_back();
    return s + '\n';
  };

  std::string out = line(cells.front()) + rule();
  for (std::size_t r = 1; r + 1 < cells.size(); ++r) out += line(cells[r]);
  out += rule() + line(cells.back());
  return out;
}

std::vector<std::pair<std::string, double>> Scheduler::stage_medians() const {
  std::vector<std::pair<std::string, double>> stages;
  for (const SystemTiming& t : timings()) {
    auto it = std::find_if(stages.begin(), stages.end(), [&](const auto& p) { return p.first == t.stage; });
    if (it == stages.end()) stages.emplace_back(t.stage, t.median_ms);
    else it->second += t.median_ms;
  }
  return stages;
}

std::string Scheduler::format_stage_table() const {
  const std::vector<std::pair<std::string, double>> stages = stage_medians();
  double total = 0.0;
  for (const auto& stage : stages) total += stage.second;
  std::size_t w = 5;
  for (const auto& [name, ms] : stages) w = std::max(w, name.size());
  char buf[160];
  std::string out;
  std::snprintf(buf, sizeof buf, " %-*s | %10s | %7s\n", static_cast<int>(w), "stage (Table 3)", "median ms", "share %");
  out += buf;
  const std::string rule = std::string(w + 2, '-') + "+" + std::string(12, '-') + "+" + std::string(9, '-') + "\n";
  out += rule;
  for (const auto& [name, ms] : stages) {
    std::snprintf(buf, sizeof buf, " %-*s | %10.3f | %7.1f\n", static_cast<int>(w), name.c_str(), ms,
                  total > 0 ? 100.0 * ms / total : 0.0);
    out += buf;
  }
  out += rule;
  std::snprintf(buf, sizeof buf, " %-*s | %10.3f | %7.1f\n", static_cast<int>(w), "total", total, total > 0 ? 100.0 : 0.0);
  return out + buf;
}

const System& Scheduler::system(std::size_t i) const {
  QUILT_ASSERT(i < entries_.size(), "Scheduler::system: index out of range");
  return *entries_[i].system;
}

}  // namespace quilt
