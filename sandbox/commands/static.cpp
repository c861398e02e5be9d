// quilt static SCENE.toml [--set k=v]... [--trace FILE.csv] [--load-steps N]
#include <cstdio>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/analysis.hpp"

namespace quilt::cli {

void add_static_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::string scene, trace;
    std::vector<std::string> sets;
    int load_steps = 4;
    double tolerance = 1e-8;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("static", "solve for static equilibrium under gravity and pins");
  cmd->add_option("scene", o->scene, "scene file (TOML)")->required();
  cmd->add_option("--set", o->sets, "override a scene key");
  cmd->add_option("--trace", o->trace, "write the probes' equilibrium positions as CSV (step 0)");
  cmd->add_option("--load-steps", o->load_steps, "load increments (default 4)")->check(CLI::PositiveNumber);
  cmd->add_option("--tolerance", o->tolerance, "relative residual (default 1e-8)")->check(CLI::Range(1e-300, 1.0));
  cmd->callback([o, &exit_code] {
    auto world = load_world(o->scene, o->sets);
    if (!world) {
      exit_code = 2;
      return;
    }
    StaticSettings s;
    s.load_steps = o->load_steps;
    s.tolerance = o->tolerance;
    s.backend = world->settings().linear_solver;
    auto r = solve_static_equilibrium(*world, s);
    if (!r.ok()) {
      std::fprintf(stderr, "error: %s\n", r.error().to_string().c_str());
      exit_code = 3;
      return;
    }
    std::fprintf(stderr, "static equilibrium: %d Newton iterations\n", r.value());
    for (const auto& p : world->probe_samples())
      std::printf("%s.%s: %.9g %.9g %.9g\n", p.body.c_str(), p.probe.c_str(), p.position.x(),
                  p.position.y(), p.position.z());
    if (!o->trace.empty()) {
      TraceWriter trace(world->body_count());
      trace.add(0, 0.0, world->probe_samples());
      if (!trace.write(o->trace)) exit_code = 4;
    }
  });
}

}  // namespace quilt::cli
