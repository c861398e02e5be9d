// quilt run SCENE.toml [--steps N] [--set k=v]... [--cut T:BODY:P:N[:R]]... [--trace FILE.csv] [--record FILE.qrp] [--profile]
#include <cstdio>
#include <optional>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "commands/interrupt_cleanup.hpp"
#include "systems/output/replay.hpp"

namespace quilt::cli {

void add_run_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::string scene, trace, record;
    std::vector<std::string> sets, cuts;
    int steps = -1;
    bool profile = false, quiet = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("run", "simulate a scene");
  cmd->add_option("scene", o->scene, "scene file (TOML)")->required();
  cmd->add_option("--steps", o->steps, "number of steps (default: [simulation] steps)")->check(CLI::Range(0, 2147483647));
  cmd->add_option("--set", o->sets, "override a scene key, e.g. body.beam.material.youngs_modulus=2e6");
  cmd->add_option("--cut", o->cuts, "cut a body at a time, TIME:BODY:px,py,pz:nx,ny,nz[:radius] (as [[events]] action = \"cut\")");
  cmd->add_option("--trace", o->trace, "write every probe's position at every step as CSV");
  cmd->add_option("--record", o->record, "write every step's state to a replay file (.qrp)");
  cmd->add_flag("--profile", o->profile, "print the per-system timing table");
  cmd->add_flag("--quiet,-q", o->quiet, "no progress output");
  cmd->callback([o, &exit_code] {
    auto world = load_world(o->scene, o->sets, o->cuts);
    if (!world) {
      exit_code = 2;
      return;
    }
    const int steps = o->steps >= 0 ? o->steps : world->settings().steps;
    TraceWriter trace(world->body_count());
    trace.add(0, 0.0, world->probe_samples());
    std::optional<ReplayWriter> replay;
    std::size_t cuts_recorded = 0, cuts_reported = 0;
    if (!o->record.empty()) {
      auto rw = ReplayWriter::open(o->record, make_replay_header(*world));
      if (!rw.ok() || !rw->append(world->state()).ok()) {
        std::fprintf(stderr, "error: %s\n", rw.ok() ? "cannot write the first replay frame" : rw.error().to_string().c_str());
        exit_code = 4;
        return;
      }
      replay.emplace(std::move(rw.value()));
      track_temporary(replay->temporary_path());
    }
    // What was simulated is kept, and nothing that was there is lost: a complete run writes
    // FILE; a failed one writes its good steps beside it (FILE → NAME.failed.EXT) and leaves
    // an earlier run's FILE as it was.
    auto finish_outputs = [&](bool failed) -> bool {
      bool ok = true;
      if (!o->trace.empty()) {
        const std::string path = failed && !is_special_file(o->trace) ? failed_output_path(o->trace) : o->trace;
        ok = trace.write(path) && ok;
        if (failed) std::fprintf(stderr, "note: the trace of the good steps is in %s\n", path.c_str());
      }
      if (replay) {
        const std::string path = failed ? failed_output_path(o->record) : o->record;
        if (auto st = replay->close_as(path); !st.ok()) {
          std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
          ok = false;
        } else if (failed) {
          std::fprintf(stderr, "note: the replay of the good steps is in %s\n", path.c_str());
        }
        forget_temporary(replay->temporary_path());
      }
      return ok;
    };
    for (int s = 1; s <= steps; ++s) {
      StepStatus st = world->step();
      if (st.failed()) {
        std::fprintf(stderr, "error: step %d (t = %.6g s) failed: %s\n", s, world->time(),
                     st.message.c_str());
        finish_outputs(/*failed=*/true);
        exit_code = 3;
        return;
      }
      for (; cuts_reported < world->cut_log().size(); ++cuts_reported) {
        const CutEvent& c = world->cut_log()[cuts_reported];
        std::string pieces;
        for (int p : c.result.pieces) pieces += (pieces.empty() ? "" : " + ") + std::to_string(p);
        if (!o->quiet) std::fprintf(stderr, "\n");
        std::fprintf(stderr, "t = %.6g s: cut body '%s' in full-space domain %d: %d faces parted, %d vertex copies; pieces of %s vertices\n",
                     c.time, world->body_name(c.body).c_str(), c.result.domain, c.result.separated_faces,
                     c.result.new_vertices, pieces.c_str());
      }
      trace.add(s, world->time(), world->probe_samples());
      if (replay) {
        if (auto st = replay->append(world->state(), replay_cuts_since(*world, cuts_recorded)); !st.ok()) {
          std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
          forget_temporary(replay->temporary_path());
          exit_code = 4;
          return;
        }
      }
      if (!o->quiet && (s % std::max(1, steps / 10) == 0 || s == steps))
        std::fprintf(stderr, "\rstep %d/%d  t = %.4f s", s, steps, world->time());
    }
    if (!o->quiet) std::fprintf(stderr, "\n");
    const auto& stats = world->stats();
    if (stats.steps > 0)
      std::fprintf(stderr, "%lld steps, %.2f Newton iterations per step\n",
                   static_cast<long long>(stats.steps),
                   static_cast<double>(stats.newton_iterations) / stats.steps);
    if (stats.sleeping_bodies > 0)
      std::fprintf(stderr, "%d of %d bodies asleep at the end ([body.sleep])\n", stats.sleeping_bodies, world->body_count());
    std::string levels;
    for (BodyId b : world->body_ids())
      if (world->level_count(b) > 0)
        levels += (levels.empty() ? "" : ", ") + world->body_name(b) + " at level " + std::to_string(world->level(b)) +
                  (world->requested_level(b) >= 0 ? " (level " + std::to_string(world->requested_level(b)) + " waiting)" : "");
    if (!levels.empty()) {
      std::fprintf(stderr, "%lld detail level switches, %lld steps a coarser level waited; at the end %s\n",
                   static_cast<long long>(stats.level_switches), static_cast<long long>(stats.deferred_level_steps), levels.c_str());
    }
    if (stats.unconverged_steps > 0)
      std::fprintf(stderr, "warning: Newton did not converge in %lld of %lld steps\n",
                   static_cast<long long>(stats.unconverged_steps), static_cast<long long>(stats.steps));
    if (stats.clamped_steps > 0)
      std::fprintf(stderr, "note: invertibility clamp active in %lld of %lld steps\n",
                   static_cast<long long>(stats.clamped_steps), static_cast<long long>(stats.steps));
    if (stats.spin_substeps > 0)
      std::fprintf(stderr, "note: %lld extra substeps for fast spins ([solver] max_turn = %g rad a step)\n",
                   static_cast<long long>(stats.spin_substeps), world->settings().max_turn);
    if (stats.contact_overflow_steps > 0)
      std::fprintf(stderr, "note: contacts outgrew the capacity reserved at creation in %lld of %lld steps (each allocated)\n",
                   static_cast<long long>(stats.contact_overflow_steps), static_cast<long long>(stats.steps));
    for (const auto& p : world->probe_samples())
      std::printf("%s.%s: %.9g %.9g %.9g\n", p.body.c_str(), p.probe.c_str(), p.position.x(),
                  p.position.y(), p.position.z());
    if (o->profile) std::printf("%s", world->timing_table().c_str());
    if (!finish_outputs(/*failed=*/false)) exit_code = 4;
  });
}

}  // namespace quilt::cli
