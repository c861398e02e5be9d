// Programmatic scenes for the subspace tests: a box beam with a chosen method, partition and
// basis, and helpers to read a body's domain state and momenta.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/world.hpp"

namespace quilt::test {

struct BeamSpec {
  Vec3 size = Vec3(1.0, 0.1, 0.1);
  std::array<int, 3> cells = {20, 4, 4};
  Material material;               ///< defaults below: StVK E = 1e7, ν = 0.35, ρ = 1000
  BodyMethod method = BodyMethod::Multidomain;
  std::vector<double> cuts = {0.5};  ///< planes x = cut (empty: one domain)
  BasisMethod basis = BasisMethod::InterfaceAware;
  int modes = 20;
  int linear_modes = 15;
  bool clamped = true;             ///< pin the face x = 0
  double dt = 1.0 / 90.0;
  Vec3 gravity = Vec3(0, 0, -9.81);
  RayleighDamping damping;
  WorldSettings settings;          ///< solver fields are copied (dt/gravity above win)
  double spring_stiffness = 0.0;
};

BeamSpec default_beam();
SceneDesc make_beam_scene(const BeamSpec& spec);
/// The error budget tests' body: an unstructured TetGen bar (~1K tets, generated in
/// scratch_dir(`mesh_scratch`)), clamped at x = 0, three plane domains, h = 1/60; max_modes 16
/// and a 30-step protocol keep the searches short (no budget error is set). Bake folder and
/// scene path under scratch_dir(`scratch`).
SceneDesc budget_bar_scene(const std::string& mesh_scratch, const std::string& scratch);
/// `scene` with its first body in full space (no domains, budget or cubature): the reference.
SceneDesc full_space_twin(const SceneDesc& scene);
/// World::create or a test failure message in `error`.
std::unique_ptr<World> make_world(const SceneDesc& scene, std::string* error = nullptr);
/// A world from scene TOML text (with `--set` overrides), as if it were the file
/// scratch_dir(dir)/<last part of dir>.toml; null after a test failure naming the error.
std::unique_ptr<World> world_from_toml(const std::string& text, const std::string& dir,
                                       const std::vector<std::string>& overrides = {});

/// Index of the body vertex nearest p.
int nearest_vertex(const World& world, const Vec3& p);

/// Σ m v, and Σ m x × v about the origin, from the reconstructed full-space state.
Vec3 linear_momentum(World& world);
Vec3 angular_momentum(World& world);
double kinetic_energy(World& world);

}  // namespace quilt::test
