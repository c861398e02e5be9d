#include "systems/world/reduced_training.hpp"

#include <random>

#include "quilt/components/basis.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/rigid_frame.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/bake_cache.hpp"
#include "quilt/world.hpp"
#include "systems/world/body_builders.hpp"

namespace quilt {

namespace {

// The full-space training's protocol (cubature_bake.cpp), so the two sources compare.
constexpr double kTrainingDt = 1.0 / 60.0;
constexpr int kStepsPerPose = 4;
constexpr int kStepsPerForce = 12;

}  // namespace

Result<std::vector<TrainingPose>> reduced_training_poses(const SceneDesc& scene, const BodyDesc& desc,
                                                         const Registry& registry, Entity body, int count, int seed,
                                                         const std::function<void(double)>& progress) {
  auto refuse = [&](const std::string& why) { return Error{scene.path, 0, "body." + desc.name + ".cubature", why}; };
  const SubspaceModel* model = registry.try_get<SubspaceModel>(body);
  const BakeReport* report = registry.try_get<BakeReport>(body);
  const Partition* partition = registry.try_get<Partition>(body);
  if (!model || !report || !partition || report->bases_file.empty())
    return refuse("reduced training needs a body baked into domains");
  if (!model->body_vertex.empty()) return refuse("reduced training is not available for method \"springs\"");
  // Attachments hold the body to rigid bodies that the training world does not have; without
  // them the bases' key (which counts attached vertices as fixed) would not match either.
  if (!desc.attachments.empty()) return refuse("reduced training does not model attachments");

  CreateOptions options;
  add_bases_bake(registry, body, options.bakes);
  SceneDesc sub;
  sub.path = scene.path;
  sub.key_lines = scene.key_lines;
  sub.settings = WorldSettings{};
  sub.settings.dt = kTrainingDt;
  sub.settings.gravity = Vec3::Zero();
  sub.settings.reconstruct = ReconstructMode::Probes;
  BodyDesc d = desc;
  d.cubature = CubatureSettingsDesc{};
  // One Newton iteration whatever the body runs: the poses sample the states the reduced
  // model reaches under random loads, which three iterations only refine, and a body that runs
  // three (a budget's choice where one step is the floor) trained three times as long: 93 s of
  // armadillo_101k's one domain at 26 modes, more than its whole plain bake.
  d.newton_iterations = 1;
  d.initial.velocity = d.initial.angular_velocity = Vec3::Zero();
  d.probes.clear();
  d.render_surface.clear();
  d.contact_enabled = false;
  sub.bodies = {d};
  Warnings warnings;
  auto made = World::create(sub, warnings, options);
  if (!made.ok()) return refuse("the training world could not be built: " + made.error().to_string());
  World& world = *made.value();
  const Registry& sub_registry = world.registry();
  const Entity e = world.entity(0);
  const SubspaceModel& sub_model = sub_registry.get<SubspaceModel>(e);
  const BakeReport& sub_report = sub_registry.get<BakeReport>(e);
  const PartitionData& part = *partition->data;
  if (!sub_report.from_cache || sub_registry.get<Partition>(e).data->domain_of_vertex != part.domain_of_vertex ||
      sub_model.modes != model->modes)
    return refuse("the training world's domains differ from the body's");

  std::mt19937_64 rng(static_cast<std::uint64_t>(seed));
  auto uniform = [&] { return static_cast<double>(rng() >> 11) * 0x1.0p-53; };  // [0, 1), portable
  const VecX& mass = model->vertex_mass;
  std::vector<TrainingPose> poses;
  int failures = 0;
  for (int step = 0; static_cast<int>(poses.size()) < count; ++step) {
    if (step % kStepsPerForce == 0) {
      // A random acceleration of up to 2 g per domain, so neighbours push against each other;
      // held until just before the next change.
      world.clear_forces(0);
      for (const DomainInfo& info : part.domains) {
        Vec3 acc(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
        acc *= 2.0 * 9.81 * uniform() / std::max(acc.norm(), 1e-12);
        for (int v : info.vertices)
          (void)world.apply_vertex_force(0, v, mass[v] * acc, (kStepsPerForce - 0.5) * kTrainingDt);
      }
    }
    if (world.step().failed()) {
      // Keep sampling from the last valid pose, at rest (the full-space training does the same).
      if (++failures > 4 * count) return refuse("the training simulation kept failing");
      const Mat3X x = world.positions(0);
      (void)world.set_state(0, Eigen::Map<const VecX>(x.data(), x.size()), VecX::Zero(x.size()));
      continue;
    }
    if ((step + 1) % kStepsPerPose != 0) continue;
    TrainingPose pose;
    for (Entity de : sub_model.domains) {
      const RigidFrame& f = sub_registry.get<RigidFrame>(de);
      pose.c.push_back(f.c);
      pose.R.push_back(f.R);
      pose.q.push_back(sub_registry.get<ReducedState>(de).q);
    }
    poses.push_back(std::move(pose));
    if (progress) progress(static_cast<double>(poses.size()) / count);
  }
  return poses;
}

}  // namespace quilt
