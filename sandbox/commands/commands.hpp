// The quilt command-line program's subcommands (no physics here: each calls the library).
#pragma once
#include <CLI/CLI.hpp>

namespace quilt::cli {

void add_run_command(CLI::App& app, int& exit_code);
void add_static_command(CLI::App& app, int& exit_code);
void add_modal_command(CLI::App& app, int& exit_code);
void add_bench_command(CLI::App& app, int& exit_code);
void add_bench_stability_command(CLI::App& bench, int& exit_code);  // bench_stability.cpp
void add_bench_peer_command(CLI::App& bench, int& exit_code);       // bench_peer.cpp
void add_bench_pareto_command(CLI::App& bench, int& exit_code);     // bench_pareto.cpp
void add_bench_tables_command(CLI::App& bench, int& exit_code);     // bench_tables.cpp
void add_bench_energy_command(CLI::App& bench, int& exit_code);     // bench_energy.cpp
void add_bench_soak_command(CLI::App& bench, int& exit_code);       // bench_soak.cpp
void add_bench_scaling_command(CLI::App& bench, int& exit_code);    // bench_scaling.cpp
void add_bench_bodies_command(CLI::App& bench, int& exit_code);     // bench_bodies.cpp
void add_bench_sleep_command(CLI::App& bench, int& exit_code);      // bench_sleep.cpp
void add_bake_command(CLI::App& app, int& exit_code);
void add_capture_command(CLI::App& app, int& exit_code);
void add_replay_command(CLI::App& app, int& exit_code);

}  // namespace quilt::cli
