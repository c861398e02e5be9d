// What a game pays per frame around the physics, on the shipped scenes:
//
//   BM_Step/<scene>      World::step() alone (the physics)
//   BM_Frame/<scene>     one 60 Hz frame as sandbox/examples/game_loop.cpp runs it: advance(1/60)
//                        (one step of the scene's h, or more when h < 1/60), then float positions
//                        and normals written into the game's buffers
//   BM_Readback/<scene>  write_surface_positions + write_surface_normals alone
//
// The per-frame overhead is BM_Frame − (steps per frame) × BM_Step. Bakes go to
// QUILT_BINARY_DIR/bench-bakes (or ./bench-bakes). Scenes are run from 60 warm-up steps on.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "quilt/quilt.hpp"

namespace quilt {
namespace {

struct Loaded {
  std::unique_ptr<World> world;
  std::vector<float> positions, normals;
};

Loaded load(const std::string& scene) {
  const char* bin = std::getenv("QUILT_BINARY_DIR");
  const std::string bakes = std::string(bin ? bin : ".") + "/bench-bakes";
  Warnings warnings;
  auto w = World::load(QUILT_SOURCE_DIR "/assets/scenes/" + scene, {"simulation.bake_dir=\"" + bakes + "\""}, warnings);
  Loaded out;
  if (!w.ok()) return out;
  out.world = std::move(w.value());
  for (int i = 0; i < 60; ++i) (void)out.world->step();
  out.positions.resize(3 * static_cast<std::size_t>(out.world->surface_vertex_count(0)));
  out.normals.resize(out.positions.size());
  return out;
}

void BM_Step(benchmark::State& state, const std::string& scene) {
  Loaded l = load(scene);
  if (!l.world) {
    state.SkipWithError(("cannot load " + scene).c_str());
    return;
  }
  for (auto _ : state) benchmark::DoNotOptimize(l.world->step());
}

void BM_Frame(benchmark::State& state, const std::string& scene) {
  Loaded l = load(scene);
  if (!l.world) {
    state.SkipWithError(("cannot load " + scene).c_str());
    return;
  }
  const std::int64_t steps0 = l.world->stats().steps;
  for (auto _ : state) {
    benchmark::DoNotOptimize(l.world->advance(1.0 / 60.0));
    benchmark::DoNotOptimize(l.world->write_surface_positions(0, l.positions));
    benchmark::DoNotOptimize(l.world->write_surface_normals(0, l.normals));
  }
  state.counters["steps_per_frame"] =
      static_cast<double>(l.world->stats().steps - steps0) / static_cast<double>(state.iterations());
}

void BM_Readback(benchmark::State& state, const std::string& scene) {
  Loaded l = load(scene);
  if (!l.world) {
    state.SkipWithError(("cannot load " + scene).c_str());
    return;
  }
  for (auto _ : state) {
    benchmark::DoNotOptimize(l.world->write_surface_positions(0, l.positions));
    benchmark::DoNotOptimize(l.world->write_surface_normals(0, l.normals));
  }
  state.counters["surface_vertices"] = static_cast<double>(l.positions.size() / 3);
}

BENCHMARK_CAPTURE(BM_Step, beam_two_domains, std::string("beam_two_domains.toml"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Frame, beam_two_domains, std::string("beam_two_domains.toml"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Readback, beam_two_domains, std::string("beam_two_domains.toml"))->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Step, box_on_hammock, std::string("contact/box_on_hammock.toml"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Frame, box_on_hammock, std::string("contact/box_on_hammock.toml"))->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Readback, box_on_hammock, std::string("contact/box_on_hammock.toml"))->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace quilt
