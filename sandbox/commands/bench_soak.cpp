// quilt bench soak SCENE.toml [--minutes M] [--impulse-every N] [--seed S] [--csv FILE]
// Runs a scene for a fixed wall time with random impulses on random vertices of its bodies,
// and reports steps, failures and resident memory over time: a run that ends with a failure
// or whose memory keeps growing is a bug (issue 19's soak: RSS at the end within 2% of minute 1).
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <random>
#include <sstream>

#include "commands/commands.hpp"
#include "commands/common.hpp"

namespace quilt::cli {
namespace {

double resident_mib() {
  std::ifstream statm("/proc/self/statm");
  long pages_total = 0, pages_resident = 0;
  statm >> pages_total >> pages_resident;
  return static_cast<double>(pages_resident) * static_cast<double>(::sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
}

}  // namespace

void add_bench_soak_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::string scene, csv;
    std::vector<std::string> sets;
    double minutes = 10.0;
    int impulse_every = 30, seed = 1;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("soak", "run a scene for a wall time with random impulses; steps, failures, memory");
  c->add_option("scene", o->scene, "scene file (TOML)")->required();
  c->add_option("--set", o->sets, "override a scene key");
  c->add_option("--minutes", o->minutes, "wall time (default 10)")->check(CLI::Range(0.01, 10000.0));
  c->add_option("--impulse-every", o->impulse_every, "steps between random impulses (default 30)")->check(CLI::Range(1, 1000000));
  c->add_option("--seed", o->seed, "random impulses' seed (default 1)");
  c->add_option("--csv", o->csv, "write elapsed s, steps, resident MiB per sample");
  c->callback([o, &exit_code] {
    auto world = load_world(o->scene, o->sets);
    if (!world) {
      exit_code = 2;
      return;
    }
    std::mt19937 rng(static_cast<unsigned>(o->seed));
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    const double h = world->settings().dt;
    using clock = std::chrono::steady_clock;
    const auto start = clock::now();
    const double seconds = 60.0 * o->minutes;
    // Samples every 1/60 of the run (10 s of a 10-minute soak).
    const double sample_every = seconds / 60.0;
    std::ostringstream csv;
    csv << "elapsed_s,steps,resident_mib\n";
    std::vector<double> rss;
    long long steps = 0, impulses = 0;
    std::string failure;
    double next_sample = 0.0, elapsed = 0.0;
    while ((elapsed = std::chrono::duration<double>(clock::now() - start).count()) < seconds) {
      if (elapsed >= next_sample) {
        rss.push_back(resident_mib());
        csv << elapsed << ',' << steps << ',' << rss.back() << '\n';
        next_sample += sample_every;
      }
      if (steps % o->impulse_every == 0) {
        // An impulse of a few m/s on a tenth of the body's mass, spread over 5 steps.
        const std::vector<BodyId> ids = world->body_ids();
        const BodyId b = ids[static_cast<std::size_t>(rng() % ids.size())];
        const int n = world->vertex_count(b);
        const int v = static_cast<int>(rng() % static_cast<unsigned>(n));
        const double mass = world->mass(b);
        const Vec3 dir = Vec3(unit(rng), unit(rng), unit(rng)).normalized();
        const double speed = 3.0;
        (void)world->apply_vertex_force(b, v, dir * (0.1 * mass * speed / (5 * h)), 5 * h);
        ++impulses;
      }
      const StepStatus st = world->step();
      if (st.failed()) {
        failure = "step " + std::to_string(steps + 1) + " (t = " + std::to_string(world->time()) + " s): " + st.message;
        break;
      }
      ++steps;
    }
    rss.push_back(resident_mib());
    csv << elapsed << ',' << steps << ',' << rss.back() << '\n';
    // Minute 1 of a 10-minute soak: the sample at a tenth of the run.
    const double early = rss[std::min<std::size_t>(rss.size() - 1, 6)];
    std::printf("%s: %.1f s wall, %lld steps (%.3f ms/step, %.1f s simulated), %lld impulses, %s\n", o->scene.c_str(),
                elapsed, steps, 1e3 * elapsed / std::max(1LL, steps), static_cast<double>(steps) * h, impulses,
                failure.empty() ? "no failure" : ("FAILED at " + failure).c_str());
    std::printf("resident memory: start %.1f MiB, at a tenth of the run %.1f MiB, end %.1f MiB (end/tenth %.4f)\n",
                rss.front(), early, rss.back(), rss.back() / early);
    if (!o->csv.empty()) {
      if (auto st = write_file_atomic(o->csv, csv.str()); !st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
    if (!failure.empty()) exit_code = 3;
  });
}

}  // namespace quilt::cli
