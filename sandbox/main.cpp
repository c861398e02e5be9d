// quilt: the command-line sandbox (run, static, modal, bench).
#include <CLI/CLI.hpp>

#include "commands/commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"quilt: real-time multi-domain subspace simulation of elastic bodies"};
  app.require_subcommand(1);
  int exit_code = 0;
  quilt::cli::add_run_command(app, exit_code);
  quilt::cli::add_static_command(app, exit_code);
  quilt::cli::add_modal_command(app, exit_code);
  quilt::cli::add_bake_command(app, exit_code);
  quilt::cli::add_bench_command(app, exit_code);
  quilt::cli::add_capture_command(app, exit_code);
  CLI11_PARSE(app, argc, argv);
  return exit_code;
}
