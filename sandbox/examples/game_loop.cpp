// A minimal game loop embedding quilt: wall-clock frames drive the fixed-step accumulator,
// the "player" pokes the beam's tip for a moment, and every frame the render surface's
// vertices are read back and interpolated between the last two steps, as a renderer would.
// Usage: game_loop [SCENE.toml] [FRAMES]
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <thread>

#include "quilt/quilt.hpp"

int main(int argc, char** argv) {
  const char* scene = argc > 1 ? argv[1] : QUILT_SOURCE_DIR "/assets/scenes/cantilever.toml";
  const int frames = argc > 2 ? std::atoi(argv[2]) : 90;

  quilt::Warnings warnings;
  auto loaded = quilt::World::load(scene, {}, warnings);
  for (const auto& w : warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  if (!loaded.ok()) {
    std::fprintf(stderr, "error: %s\n", loaded.error().to_string().c_str());
    return 1;
  }
  quilt::World& world = *loaded.value();
  const quilt::BodyId body = 0;
  const quilt::RenderSurface& surface = world.surface(body);
  // The surface vertex farthest along +x: where the player pushes.
  quilt::Mat3X current, previous, drawn;
  world.surface_positions(body, current);
  Eigen::Index tip_local = 0;
  current.row(0).maxCoeff(&tip_local);
  const int tip = surface.vertices[tip_local];
  previous = current;

  using clock = std::chrono::steady_clock;
  auto last = clock::now();
  double worst_frame_ms = 0.0;
  for (int frame = 0; frame < frames; ++frame) {
    // 1. Input: a sideways shove during the first third of a second.
    if (world.time() < 0.33) world.apply_vertex_force(body, tip, quilt::Vec3(0.0, 20.0, 0.0));

    // 2. Physics: however much wall time passed, in fixed steps.
    const auto now = clock::now();
    const double frame_dt = std::chrono::duration<double>(now - last).count();
    last = now;
    const std::int64_t steps_before = world.stats().steps;
    const quilt::StepStatus status = world.advance(frame_dt);
    if (status.failed()) {
      std::fprintf(stderr, "frame %d: simulation failed: %s\n", frame, status.message.c_str());
      return 2;
    }
    if (world.stats().steps != steps_before) {
      previous = current;
      world.surface_positions(body, current);
    }

    // 3. Render: blend the last two states by the accumulator's leftover fraction.
    const double alpha = world.interpolation_alpha();
    drawn = (1.0 - alpha) * previous + alpha * current;
    if (!drawn.allFinite()) return 3;
    if (frame % 30 == 0)
      std::printf("frame %3d  t = %.3f s  %zu surface vertices, %zu triangles  tip y = %+.4f m\n", frame,
                  world.time(), surface.vertices.size(), surface.triangles.size(), drawn(1, tip_local));

    // 4. Wait for the next 60 Hz frame.
    const double spent_ms = std::chrono::duration<double, std::milli>(clock::now() - now).count();
    worst_frame_ms = std::max(worst_frame_ms, spent_ms);
    std::this_thread::sleep_until(now + std::chrono::microseconds(16667));
  }
  std::printf("%d frames, %lld physics steps, slowest frame %.1f ms\n", frames,
              static_cast<long long>(world.stats().steps), worst_frame_ms);
  return 0;
}
