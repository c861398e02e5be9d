// Minimal embedding of quilt: load a scene, step it from a game loop's frame times with the
// fixed-step accumulator, push one vertex, read positions back.
#include <cstdio>

#include "quilt/quilt.hpp"

int main(int argc, char** argv) {
  const char* scene = argc > 1 ? argv[1] : QUILT_SOURCE_DIR "/assets/scenes/cantilever.toml";
  quilt::Warnings warnings;
  auto loaded = quilt::World::load(scene, {}, warnings);
  for (const auto& w : warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
  if (!loaded.ok()) {
    std::fprintf(stderr, "error: %s\n", loaded.error().to_string().c_str());
    return 1;
  }
  quilt::World& world = *loaded.value();
  const quilt::BodyId beam = 0;
  const int tip = world.vertex_count(beam) - 1;

  // A push held for a sixth of a second, across however many steps the frames take.
  if (auto pushed = world.apply_vertex_force(beam, tip, quilt::Vec3(0.0, 5.0, 0.0), 1.0 / 6.0); !pushed.ok()) {
    std::fprintf(stderr, "error: %s\n", pushed.error().to_string().c_str());
    return 1;
  }
  const double frame_dt = 1.0 / 60.0;  // what the game measured for this frame
  for (int frame = 0; frame < 30; ++frame) {
    const quilt::StepStatus status = world.advance(frame_dt);
    if (status.failed()) {
      std::fprintf(stderr, "step failed: %s\n", status.message.c_str());
      return 2;
    }
    const quilt::Mat3X x = world.positions(beam);  // what a renderer would draw
    if (frame % 10 == 9)
      std::printf("frame %2d  t = %.3f s  tip = (%.4f, %.4f, %.4f)\n", frame, world.time(),
                  x(0, tip), x(1, tip), x(2, tip));
  }
  return 0;
}
