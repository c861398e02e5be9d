// A game against the installed package, compiled with its own flags (tests/package): builds the
// drop scene (a block in two domains falling on a Bullet plane), steps it, reads positions, the
// render surface, the rigid body's state, saves and restores the state and checks that the
// restored run repeats the original bit for bit. Memory allocated by the library is freed here
// and the other way round, which is what breaks when the Eigen layouts differ.
// Usage: consumer SCENE.toml BAKE_DIR
#include <cmath>
#include <cstdio>
#include <string>

#include "quilt/abi.hpp"
#include "quilt/quilt.hpp"

namespace {
int failures = 0;
void check(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "FAILED: %s\n", what);
    ++failures;
  }
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: consumer SCENE.toml BAKE_DIR\n");
    return 2;
  }
  if (const std::string abi = quilt::check_abi(); !abi.empty()) {
    std::fprintf(stderr, "%s\n", abi.c_str());
    return 1;
  }
  quilt::Warnings warnings;
  auto loaded = quilt::World::load(argv[1], {"simulation.bake_dir=\"" + std::string(argv[2]) + "\""}, warnings);
  if (!loaded.ok()) {
    std::fprintf(stderr, "%s\n", loaded.error().to_string().c_str());
    return 1;
  }
  quilt::World& world = *loaded.value();
  check(world.body_count() == 1 && world.rigid_count() == 1, "one body and one rigid body");

  quilt::Mat3X surface;  // resized by the library, freed here
  for (int i = 0; i < 20; ++i) {
    check(!world.step().failed(), "step");
    world.surface_positions(0, surface);
  }
  const quilt::Mat3X x = world.positions(0);  // allocated in the library, freed here
  check(x.cols() == world.vertex_count(0) && x.allFinite(), "positions");
  check(surface.cols() == static_cast<Eigen::Index>(world.surface(0).vertices.size()) && surface.allFinite(),
        "surface positions");
  auto ground_state = world.rigid_state(0);
  check(ground_state.ok() && !world.rigid_state(1).ok() && !world.rigid_state(-1).ok(), "rigid handles checked");
  const quilt::RigidStateRecord ground = ground_state.ok() ? ground_state.value() : quilt::RigidStateRecord{};
  check(ground.position.allFinite() && std::abs(ground.orientation.norm() - 1.0) < 1e-12, "rigid state");

  const quilt::WorldState saved = world.state();
  for (int i = 0; i < 10; ++i) check(!world.step().failed(), "step after save");
  const quilt::Mat3X first = world.positions(0);
  check(world.restore(saved).ok(), "restore");
  for (int i = 0; i < 10; ++i) check(!world.step().failed(), "step after restore");
  const quilt::Mat3X again = world.positions(0);
  check(first == again, "restored run repeats bit for bit");
  check((first - x).norm() > 0.0, "the block moved");

  std::printf("consumer: %d vertices, %ld surface vertices, %d steps, %d failures\n", world.vertex_count(0),
              static_cast<long>(surface.cols()), static_cast<int>(world.stats().steps), failures);
  return failures == 0 ? 0 : 1;
}
