// quilt: the command-line sandbox (run, static, modal, bench).
#include <CLI/CLI.hpp>
#include <unistd.h>

#include <cstdlib>

#include "commands/commands.hpp"
#include "commands/interrupt_cleanup.hpp"
#include "quilt/io_assimp.hpp"

int main(int argc, char** argv) {
  // libgomp reads OMP_WAIT_POLICY when it loads, before main, so the only way to choose it
  // for ourselves is to re-run with it set. Passive waiting: idle OpenMP threads sleep instead
  // of spinning, which on 2 shared cores is what keeps a spinning worker from stealing the
  // core the serial factorization needs (quilt bench full, ms/step: mat40x40 1668 → 340,
  // armadillo_101k 7000 → 2766). A user's own setting is left alone.
  if (!std::getenv("OMP_WAIT_POLICY")) {
    setenv("OMP_WAIT_POLICY", "passive", 1);
    execv("/proc/self/exe", argv);  // only returns on failure: carry on as we are
  }
  quilt::enable_assimp_import();
  quilt::cli::install_interrupt_cleanup();
  CLI::App app{"quilt: real-time multi-domain subspace simulation of elastic bodies"};
  app.require_subcommand(1);
  int exit_code = 0;
  quilt::cli::add_run_command(app, exit_code);
  quilt::cli::add_static_command(app, exit_code);
  quilt::cli::add_modal_command(app, exit_code);
  quilt::cli::add_bake_command(app, exit_code);
  quilt::cli::add_bench_command(app, exit_code);
  quilt::cli::add_capture_command(app, exit_code);
  quilt::cli::add_replay_command(app, exit_code);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // CLI11 prints the message (or the help); every usage error exits 2, as documented,
    // instead of CLI11's own codes (104–109).
    const int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }
  return exit_code;
}
