// Small helpers shared by the subcommands: loading a world with messages, trace CSV.
#pragma once
#include <chrono>
#include <cstdio>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"

namespace quilt::cli {

inline void print_warnings(const Warnings& w) {
  for (const auto& s : w) std::fprintf(stderr, "warning: %s\n", s.c_str());
}

inline std::unique_ptr<World> load_world(const std::string& scene,
                                         const std::vector<std::string>& sets,
                                         const std::vector<std::string>& cuts = {}) {
  Warnings warnings;
  auto desc = load_scene(scene, sets);
  if (!desc.ok()) {
    std::fprintf(stderr, "error: %s\n", desc.error().to_string().c_str());
    return nullptr;
  }
  for (const std::string& c : cuts)
    if (auto st = add_cut_event(desc.value(), c); !st.ok()) {
      std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
      return nullptr;
    }
  auto world = World::create(desc.value(), warnings);
  print_warnings(warnings);
  if (!world.ok()) {
    std::fprintf(stderr, "error: %s\n", world.error().to_string().c_str());
    return nullptr;
  }
  // The scene's camera is where detail is wanted: bodies with [body.budget] level_distances
  // take their level from its distance.
  if (desc->camera.given) world.value()->set_detail_point(desc->camera.position);
  return std::move(world.value());
}

/// Steps `world` 1 + `steps` times and returns the ms of all but the first, the warm-up (first
/// factorization, page faults), after which the stage timings are reset. An empty list after
/// printing which step failed and why, prefixed by `what`.
inline std::vector<double> timed_steps(World& world, int steps, const std::string& what) {
  std::vector<double> ms;
  ms.reserve(static_cast<std::size_t>(steps));
  for (int s = 0; s <= steps; ++s) {
    const auto t0 = std::chrono::steady_clock::now();
    const StepStatus st = world.step();
    const double dt = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    if (st.failed()) {
      std::fprintf(stderr, "error: %s: step %d failed: %s\n", what.c_str(), s, st.message.c_str());
      return {};
    }
    if (s == 0) {
      world.reset_timings();
      continue;
    }
    ms.push_back(dt);
  }
  return ms;
}

/// Accumulates `step,time,probe,x,y,z` rows; written atomically at the end.
class TraceWriter {
 public:
  explicit TraceWriter(int body_count) : multi_(body_count > 1) {
    out_ << "step,time,probe,x,y,z\n";
    out_.precision(17);
  }
  void add(long step, double time, const std::vector<ProbeSample>& samples) {
    for (const auto& s : samples) {
      out_ << step << ',' << time << ',' << (multi_ ? s.body + "." + s.probe : s.probe) << ','
           << s.position.x() << ',' << s.position.y() << ',' << s.position.z() << '\n';
    }
  }
  bool write(const std::string& path) {
    auto st = write_file_atomic(path, out_.str());
    if (!st.ok()) std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
    return st.ok();
  }

 private:
  bool multi_;
  std::ostringstream out_;
};

}  // namespace quilt::cli
