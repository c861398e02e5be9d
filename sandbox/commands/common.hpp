// Small helpers shared by the subcommands: loading a world with messages, trace CSV.
#pragma once
#include <cstdio>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/world.hpp"

namespace quilt::cli {

inline void print_warnings(const Warnings& w) {
  for (const auto& s : w) std::fprintf(stderr, "warning: %s\n", s.c_str());
}

inline std::unique_ptr<World> load_world(const std::string& scene,
                                         const std::vector<std::string>& sets) {
  Warnings warnings;
  auto world = World::load(scene, sets, warnings);
  print_warnings(warnings);
  if (!world.ok()) {
    std::fprintf(stderr, "error: %s\n", world.error().to_string().c_str());
    return nullptr;
  }
  return std::move(world.value());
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
