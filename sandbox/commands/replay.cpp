// quilt replay FILE.qrp [--trace FILE.csv] [--info]
// Rebuilds probe traces from a recorded run without simulating: each frame's state is restored
// into the world built from the recorded scene, and the probes are read from it.
#include <cstdio>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "systems/output/replay.hpp"

namespace quilt::cli {

void add_replay_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::string file, trace;
    bool info = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("replay", "re-read a recorded run (.qrp) without simulating");
  cmd->add_option("replay", o->file, "replay file written by quilt run --record")->required();
  cmd->add_option("--trace", o->trace, "write every probe's position at every recorded step as CSV");
  cmd->add_flag("--info", o->info, "print the replay's header");
  cmd->callback([o, &exit_code] {
    auto replay = read_replay(o->file);
    if (!replay.ok()) {
      std::fprintf(stderr, "error: %s\n", replay.error().to_string().c_str());
      exit_code = 2;
      return;
    }
    const ReplayHeader& h = replay->header;
    if (o->info) {
      std::printf("scene: %s\n", h.scene_path.c_str());
      for (const auto& s : h.overrides) std::printf("  --set %s\n", s.c_str());
      std::printf("dt: %.9g s, %zu frames, recorded with %d threads\n", h.dt, replay->frames.size(), h.threads);
      for (const auto& b : h.bodies) {
        int r = 0;
        for (int m : b.domain_modes) r += m;
        if (b.subspace) std::printf("body %s: %zu domains, %d modes\n", b.name.c_str(), b.domain_modes.size(), r);
        else std::printf("body %s: full space, %d vertices\n", b.name.c_str(), b.vertices);
        for (std::size_t k = 0; k < b.level_modes.size(); ++k) {
          std::string modes;
          for (int m : b.level_modes[k]) {
            if (!modes.empty()) modes += ' ';
            modes += std::to_string(m);
          }
          std::printf("  detail level %zu: modes [%s]\n", k, modes.c_str());
        }
      }
      for (std::size_t i = 1; i < replay->frames.size(); ++i)
        for (std::size_t b = 0; b < h.bodies.size(); ++b)
          if (replay->frames[i].bodies[b].level != replay->frames[i - 1].bodies[b].level)
            std::printf("level %d from frame %zu (t = %.6g s): body %s\n", replay->frames[i].bodies[b].level, i,
                        replay->frames[i].time, h.bodies[b].name.c_str());
      std::printf("rigid bodies: %d\n", h.rigid_count);
      for (std::size_t i = 0; i < replay->cuts.size(); ++i)
        for (const ReplayCut& c : replay->cuts[i])
          std::printf("cut before frame %zu (t = %.6g s): body %s, point [%.6g, %.6g, %.6g], normal [%.6g, %.6g, %.6g], radius %.6g\n",
                      i, replay->frames[i].time, h.bodies[static_cast<std::size_t>(c.body)].name.c_str(), c.point.x(),
                      c.point.y(), c.point.z(), c.normal.x(), c.normal.y(), c.normal.z(), c.radius);
    }
    if (o->trace.empty()) return;
    Warnings warnings;
    auto world = load_replay_world(h, warnings);
    print_warnings(warnings);
    if (!world.ok()) {
      std::fprintf(stderr, "error: %s\n", world.error().to_string().c_str());
      exit_code = 2;
      return;
    }
    TraceWriter trace((*world)->body_count());
    std::size_t cuts_made = 0;
    for (std::size_t i = 0; i < replay->frames.size(); ++i) {
      const WorldState& s = replay->frames[i];
      if (auto st = restore_replay_frame(**world, *replay, i, cuts_made); !st.ok()) {
        std::fprintf(stderr, "error: %s: frame %zu: %s\n", o->file.c_str(), i, st.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      trace.add(static_cast<long>(s.step), s.time, (*world)->probe_samples());
    }
    if (!trace.write(o->trace)) exit_code = 4;
  });
}

}  // namespace quilt::cli
