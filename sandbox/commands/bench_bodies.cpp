// quilt bench bodies SCENE.toml [--counts 1 4 16] [--steps N] [--axis x|y|z] [--set k=v]...
// ms/step of a scene's body 0 copied N times side by side (issue 15, many bodies), with the
// step's work spread across the bodies and inside each body ([simulation] parallel = "bodies"
// and "domains") and what "auto" picks. The copies stand in a row along --axis, one body
// extent and a half apart, each with its pins, probes and plane or box domains moved with it;
// each bakes once into the scene's bake folder (their rest positions differ, so their keys do).
#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <sstream>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/util/profile.hpp"
#include "systems/step/body_parallel.hpp"

namespace quilt::cli {

namespace {

SceneDesc copies_of(const SceneDesc& base, int count, int axis, double spacing, BodyParallelism mode) {
  SceneDesc s = base;
  s.settings.parallel = mode;
  s.bodies.clear();
  for (int k = 0; k < count; ++k) {
    BodyDesc b = base.bodies.at(0);
    Vec3 shift = Vec3::Zero();
    shift[axis] = spacing * k;
    b.name += "_" + std::to_string(k);
    b.initial.translation += shift;
    for (PinDesc& p : b.pins) p.box_min += shift, p.box_max += shift;
    for (ProbeDesc& p : b.probes) p.point += shift;
    // Plane and box domains are in world coordinates too.
    for (Eigen::Vector4d& p : b.partition.planes) p[3] += p.head<3>().dot(shift);
    for (auto& [lo, hi] : b.partition.boxes) lo += shift, hi += shift;
    s.bodies.push_back(std::move(b));
  }
  return s;
}

}  // namespace

void add_bench_bodies_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::string scene, axis = "y", csv;
    std::vector<std::string> sets;
    std::vector<int> counts{1, 4, 16};
    int steps = 60;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("bodies", "ms/step of N copies of a scene's body, parallel across and inside bodies");
  c->add_option("scene", o->scene, "scene file (TOML); its body 0 is copied")->required();
  c->add_option("--set", o->sets, "override a scene key");
  c->add_option("--counts", o->counts, "numbers of copies (default 1 4 16)")->check(CLI::Range(1, 4096));
  c->add_option("--steps", o->steps, "timed steps after one warm-up step (default 60)")->check(CLI::Range(1, 100000));
  c->add_option("--axis", o->axis, "axis the copies stand along (default y)")->check(CLI::IsMember({"x", "y", "z"}));
  c->add_option("--csv", o->csv, "also write the table as CSV");
  c->callback([o, &exit_code] {
    auto loaded = load_scene(o->scene, o->sets);
    if (!loaded.ok()) {
      std::fprintf(stderr, "error: %s\n", loaded.error().to_string().c_str());
      exit_code = 2;
      return;
    }
    const SceneDesc& base = loaded.value();
    if (base.bodies.empty()) {
      std::fprintf(stderr, "error: %s: the scene has no [[body]] to copy\n", o->scene.c_str());
      exit_code = 2;
      return;
    }
    if (!base.bodies[0].attachments.empty()) {
      std::fprintf(stderr, "error: %s: body 0 is attached to a rigid body; copies would share it\n", o->scene.c_str());
      exit_code = 2;
      return;
    }
    const int axis = o->axis == "x" ? 0 : o->axis == "y" ? 1 : 2;
    double spacing = 0.0;
    auto build = [&](int count, BodyParallelism mode) -> std::unique_ptr<World> {
      Warnings w;
      auto made = World::create(copies_of(base, count, axis, spacing, mode), w);
      if (!made.ok()) {
        std::fprintf(stderr, "error: %s\n", made.error().to_string().c_str());
        return nullptr;
      }
      return std::move(made.value());
    };
    // `across`: what the stages decide for this world (bodies_side_by_side, the rule they apply).
    auto run = [&](int count, BodyParallelism mode, double& ms_out, bool* across = nullptr) -> bool {
      auto world = build(count, mode);
      if (!world) return false;
      if (across) {
        std::vector<Entity> bodies;
        world->registry().view<SubspaceModel>().each([&](Entity e, SubspaceModel&) { bodies.push_back(e); });
        *across = bodies.size() > 1 && bodies_side_by_side(world->registry(), bodies, mode);
      }
      const std::vector<double> ms = timed_steps(*world, o->steps, std::to_string(count) + " bodies");
      if (ms.empty()) return false;
      ms_out = median(ms);
      return true;
    };
    {
      // One body extent and a half along the axis, from one body before any step.
      auto one = build(1, BodyParallelism::Auto);
      if (!one) {
        exit_code = 3;
        return;
      }
      const Mat3X x = one->positions(one->body_ids().front());
      const Vec3 extent = x.rowwise().maxCoeff() - x.rowwise().minCoeff();
      spacing = extent[axis] + 0.5 * extent.maxCoeff();
    }
    std::ostringstream csv;
    csv << "bodies,threads,steps,ms_domains,ms_bodies,ms_auto,auto_choice\n";
    std::printf("%s, body '%s' copied along %s every %.3f m, %d threads, median of %d steps:\n", o->scene.c_str(),
                base.bodies[0].name.c_str(), o->axis.c_str(), spacing, omp_get_max_threads(), o->steps);
    std::printf("%8s %14s %14s %14s %12s %14s\n", "bodies", "inside ms", "across ms", "auto ms", "auto picks", "auto ms/body");
    for (int count : o->counts) {
      double inside = 0, across = 0, automatic = 0;
      bool picks_across = false;
      if (!run(count, BodyParallelism::Domains, inside) || !run(count, BodyParallelism::Bodies, across) ||
          !run(count, BodyParallelism::Auto, automatic, &picks_across)) {
        exit_code = 3;
        return;
      }
      std::printf("%8d %14.3f %14.3f %14.3f %12s %14.3f\n", count, inside, across, automatic,
                  picks_across ? "across" : "inside", automatic / count);
      csv << count << ',' << omp_get_max_threads() << ',' << o->steps << ',' << inside << ',' << across << ','
          << automatic << ',' << (picks_across ? "across" : "inside") << '\n';
    }
    if (!o->csv.empty()) {
      if (auto st = write_file_atomic(o->csv, csv.str()); !st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
  });
}

}  // namespace quilt::cli
