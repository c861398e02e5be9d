#include "tests/support/domain_scenes.hpp"

#include <gtest/gtest.h>

#include <filesystem>

#include "quilt/components/fem_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt::test {

BeamSpec default_beam() {
  BeamSpec b;
  b.material.model = MaterialModel::StVK;
  b.material.youngs_modulus = 1e7;
  b.material.poisson_ratio = 0.35;
  b.material.density = 1000.0;
  return b;
}

SceneDesc make_beam_scene(const BeamSpec& spec) {
  SceneDesc s;
  s.path = "beam.toml";
  s.settings = spec.settings;
  s.settings.dt = spec.dt;
  s.settings.gravity = spec.gravity;
  BodyDesc b;
  b.name = "beam";
  b.mesh.generated_box = true;
  b.mesh.box_size = spec.size;
  b.mesh.box_cells = spec.cells;
  b.method = spec.method;
  b.material = spec.material;
  b.damping = spec.damping;
  b.spring_stiffness = spec.spring_stiffness;
  if (spec.method != BodyMethod::Full && spec.method != BodyMethod::Subspace && !spec.cuts.empty()) {
    b.has_domains = true;
    b.partition.method = PartitionMethod::Planes;
    for (double c : spec.cuts) b.partition.planes.push_back(Eigen::Vector4d(1, 0, 0, c));
  }
  b.basis.method = spec.basis;
  b.basis.modes = spec.modes;
  b.basis.linear_modes = spec.linear_modes;
  if (spec.clamped) b.pins.push_back({Vec3(-1e-6, -1, -1), Vec3(1e-6, 1, 1)});
  b.probes.push_back({"tip", Vec3(spec.size.x(), spec.size.y() / 2, spec.size.z() / 2)});
  s.bodies.push_back(b);
  return s;
}

SceneDesc budget_bar_scene(const std::string& mesh_scratch, const std::string& scratch) {
  BeamSpec spec = default_beam();
  spec.cuts = {1.0 / 3.0, 2.0 / 3.0};
  spec.dt = 1.0 / 60.0;
  SceneDesc s = make_beam_scene(spec);
  BodyDesc& b = s.bodies[0];
  b.mesh = MeshSource{};
  b.mesh.tets = unstructured_bar(3e-5, mesh_scratch);
  b.budget.max_modes = 16;        // the targets here need at most 9; 40 (the default) only costs time
  b.budget.reference_steps = 30;  // half the default second
  s.bake_dir = scratch_dir(scratch);
  s.path = s.bake_dir + "/bar.toml";
  return s;
}

SceneDesc full_space_twin(const SceneDesc& scene) {
  SceneDesc full = scene;
  BodyDesc& b = full.bodies[0];
  b.method = BodyMethod::Full;
  b.has_domains = false;
  b.budget = BudgetDesc{};
  b.cubature = CubatureSettingsDesc{};
  return full;
}

std::unique_ptr<World> make_world(const SceneDesc& scene, std::string* error) {
  Warnings w;
  auto r = World::create(scene, w);
  if (!r.ok()) {
    if (error) *error = r.error().to_string();
    return nullptr;
  }
  return std::move(r.value());
}

std::unique_ptr<World> world_from_toml(const std::string& text, const std::string& dir,
                                       const std::vector<std::string>& overrides) {
  const std::string name = std::filesystem::path(dir).filename().string();
  auto scene = parse_scene(text, scratch_dir(dir) + "/" + name + ".toml", overrides);
  EXPECT_TRUE(scene.ok()) << (scene.ok() ? "" : scene.error().to_string());
  if (!scene.ok()) return nullptr;
  std::string error;
  auto w = make_world(scene.value(), &error);
  EXPECT_TRUE(w) << error;
  return w;
}

int nearest_vertex(const World& world, const Vec3& p) {
  const Mat3X x = world.positions(0);
  int best = 0;
  (x.colwise() - p).colwise().squaredNorm().minCoeff(&best);
  return best;
}

namespace {
const VecX& masses(World& w) { return w.registry().get<FemModel>(w.entity(0)).vertex_mass; }
}  // namespace

Vec3 linear_momentum(World& world) {
  const Mat3X v = world.velocities(0);
  return v * masses(world);
}

Vec3 angular_momentum(World& world) {
  const Mat3X x = world.positions(0), v = world.velocities(0);
  const VecX& m = masses(world);
  Vec3 L = Vec3::Zero();
  for (int k = 0; k < x.cols(); ++k) L += m[k] * x.col(k).cross(v.col(k));
  return L;
}

double kinetic_energy(World& world) {
  const Mat3X v = world.velocities(0);
  return 0.5 * (v.colwise().squaredNorm().transpose().array() * masses(world).array()).sum();
}

}  // namespace quilt::test
