// quilt bench sleep SCENE.toml [--steps N] [--max-steps M] [--set k=v]... [--csv FILE]
// What a sleeping body costs against an awake one (issue 18, [body.sleep]): the scene runs until
// its body 0 falls asleep (at most M steps); then N steps of that world (asleep) and N steps of
// the same scene with sleeping off, run to the same point (awake, at rest), are timed.
#include <omp.h>

#include <cstdio>
#include <sstream>

#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/util/profile.hpp"

namespace quilt::cli {

void add_bench_sleep_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::string scene, csv;
    std::vector<std::string> sets;
    int steps = 200, max_steps = 3000;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("sleep", "ms/step of a scene's body 0 asleep against the same body awake at rest");
  c->add_option("scene", o->scene, "scene file (TOML)")->required();
  c->add_option("--set", o->sets, "override a scene key");
  c->add_option("--steps", o->steps, "timed steps each way after one warm-up step (default 200)")->check(CLI::Range(1, 100000));
  c->add_option("--max-steps", o->max_steps, "steps to wait for body 0 to fall asleep (default 3000)")->check(CLI::Range(1, 10000000));
  c->add_option("--csv", o->csv, "also write the result as CSV");
  c->callback([o, &exit_code] {
    auto sleepy = load_world(o->scene, o->sets);
    if (!sleepy) {
      exit_code = 2;
      return;
    }
    if (sleepy->body_count() == 0) {
      std::fprintf(stderr, "error: %s: the scene has no [[body]]\n", o->scene.c_str());
      exit_code = 2;
      return;
    }
    const BodyId b = sleepy->body_ids().front();
    std::vector<std::string> awake_sets = o->sets;
    awake_sets.push_back("body." + sleepy->body_name(b) + ".sleep.enabled=false");
    auto awake = load_world(o->scene, awake_sets);
    if (!awake) {
      exit_code = 2;
      return;
    }
    int settled = 0;
    for (; settled < o->max_steps && !sleepy->asleep(b); ++settled) {
      const StepStatus a = sleepy->step(), w = awake->step();
      if (a.failed() || w.failed()) {
        std::fprintf(stderr, "error: step %d failed: %s\n", settled, (a.failed() ? a : w).message.c_str());
        exit_code = 3;
        return;
      }
    }
    if (!sleepy->asleep(b)) {
      std::fprintf(stderr, "error: %s: body '%s' did not fall asleep in %d steps ([body.sleep] enabled, energy, time)\n",
                   o->scene.c_str(), sleepy->body_name(b).c_str(), o->max_steps);
      exit_code = 3;
      return;
    }
    const std::vector<double> asleep_ms = timed_steps(*sleepy, o->steps, "asleep");
    const std::vector<double> awake_ms = timed_steps(*awake, o->steps, "awake");
    if (asleep_ms.empty() || awake_ms.empty() || !sleepy->asleep(b)) {
      if (!sleepy->asleep(b)) std::fprintf(stderr, "error: body '%s' woke during the timed steps\n", sleepy->body_name(b).c_str());
      exit_code = 3;
      return;
    }
    const double ms_asleep = median(asleep_ms), ms_awake = median(awake_ms);
    std::printf("%s, body '%s': asleep after %d steps (%.2f s); median of %d steps, %d threads: awake %.4f ms, "
                "asleep %.4f ms (%.2f%% of awake)\n",
                o->scene.c_str(), sleepy->body_name(b).c_str(), settled, settled * sleepy->settings().dt, o->steps,
                omp_get_max_threads(), ms_awake, ms_asleep, 100.0 * ms_asleep / ms_awake);
    if (!o->csv.empty()) {
      std::ostringstream csv;
      csv << "scene,body,settle_steps,threads,steps,ms_awake,ms_asleep\n"
          << o->scene << ',' << sleepy->body_name(b) << ',' << settled << ',' << omp_get_max_threads() << ','
          << o->steps << ',' << ms_awake << ',' << ms_asleep << '\n';
      if (auto st = write_file_atomic(o->csv, csv.str()); !st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
  });
}

}  // namespace quilt::cli
