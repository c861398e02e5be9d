// quilt modal SCENE.toml [--count K] [--json]
#include <cstdio>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/analysis.hpp"

namespace quilt::cli {

void add_modal_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::string scene;
    std::vector<std::string> sets;
    int count = 10;
    bool json = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("modal", "natural frequencies of the scene's first body");
  cmd->add_option("scene", o->scene, "scene file (TOML)")->required();
  cmd->add_option("--set", o->sets, "override a scene key");
  cmd->add_option("--count", o->count, "number of frequencies (default 10)")->check(CLI::PositiveNumber);
  cmd->add_flag("--json", o->json, "print {\"frequencies_hz\": [...]}");
  cmd->callback([o, &exit_code] {
    auto world = load_world(o->scene, o->sets);
    if (!world) {
      exit_code = 2;
      return;
    }
    Warnings warnings;
    auto r = compute_body_modes(*world, 0, o->count, warnings);
    print_warnings(warnings);
    if (!r.ok()) {
      std::fprintf(stderr, "error: %s\n", r.error().to_string().c_str());
      exit_code = 3;
      return;
    }
    const auto f = r->frequencies_hz();
    if (o->json) {
      std::printf("{\"frequencies_hz\": [");
      for (std::size_t i = 0; i < f.size(); ++i) std::printf("%s%.10g", i ? ", " : "", f[i]);
      std::printf("]}\n");
    } else {
      std::printf("body '%s': %zu lowest natural frequencies%s\n", world->body_name(0).c_str(),
                  f.size(), r->rigid_eigenvalues.size() ? " (6 rigid modes removed)" : "");
      for (std::size_t i = 0; i < f.size(); ++i) std::printf("  %2zu  %12.6f Hz\n", i + 1, f[i]);
    }
  });
}

}  // namespace quilt::cli
