// quilt bench tables SCENE... --out DIR [--modes 20 30 40] [--steps N] [--samples N]
//                   [--single-max-dofs N] [--training-poses N] [--set k=v]...
// The paper's Tables 3 and 4 for each scene (body 0, which must have [body.domains]) at each
// mode count:
//  - Table 3 (DIR/table3.csv): multidomain with optimized domain cubature and uniform interface
//    cubature ("ours"): DoFs, interface tets, cubature tets (interface / total) and the median ms
//    of each Table 3 stage (the scheduler's per-system medians summed by stage) and of the step.
//  - Table 4 (DIR/table4.csv): frame rate = 1000 / median ms per step (one step per frame) of
//      single domain   method subspace with as many DoFs as the multidomain body (r = its DoFs,
//                      less 6 when the body is free), optimized cubature with max(samples, 2r)
//                      elements; skipped above --single-max-dofs (default 300) because its bake
//                      (an r-mode basis of the whole mesh) and its dense r × r step take minutes;
//      no interface cubature  multidomain, domain cubature, interface tets evaluated exactly;
//      ours            multidomain, domain and uniform interface cubature.
//  DIR/tables.md renders both as Markdown, DIR/tables.png charts Table 4 (log frame rate).
// Each run: one warm-up step, then --steps timed steps (default 30) or 20 s, whichever ends first.
// Bakes are cached in DIR/bakes. Measured run time on 2 shared cores: beam, hammock and
// caterpillar at 20/30/40 modes 3.4 min with their bakes mostly cached; armadillo_101k at 20 modes
// 20 s cached, about 12 minutes cold (two partitions' cubature training and the bases; use
// --training-poses 20 to halve the training). Exit codes: 0 ok, 2 bad options or scene, 4 an
// output could not be written. A configuration that cannot be built or fails is a row with a note.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "commands/bench_configs.hpp"
#include "commands/bench_output.hpp"
#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/schedule/scheduler.hpp"
#include "quilt/engine/util/profile.hpp"

namespace quilt::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

struct TableRun {
  std::string scene, column, method, cubature;
  int table_modes = 0;  ///< the row of the tables (modes per domain of the multidomain runs)
  int modes = 0, dofs = 0, vertices = 0, tets = 0, domains = 0, steps = 0;
  CubatureCounts counts;
  double ms = kNaN;
  std::map<std::string, double> stage_ms;  // Table 3 stage → summed system medians
  double build_s = 0;
  std::string note;
};

void time_steps(World& w, int steps, TableRun& run) {
  std::vector<double> ms;
  const auto start = Clock::now();
  for (int s = 0; s <= steps; ++s) {
    const auto t0 = Clock::now();
    const StepStatus st = w.step();
    const double t = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (st.failed()) {
      run.note = "step " + std::to_string(s) + " failed: " + st.message;
      break;
    }
    if (s == 0) {
      w.reset_timings();  // warm-up: first factorization, page faults
      continue;
    }
    ms.push_back(t);
    if (ms.size() >= 3 && std::chrono::duration<double>(Clock::now() - start).count() > 20.0) break;
  }
  run.steps = static_cast<int>(ms.size());
  run.ms = ms.empty() ? kNaN : median(ms);
  for (const auto& [name, stage_ms] : w.scheduler().stage_medians()) run.stage_ms[name] = stage_ms;
}

std::string num(double v, const char* f = "%.1f") {
  if (!std::isfinite(v)) return "–";
  char buf[48];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}

double stage(const TableRun& r, const char* name) {
  auto it = r.stage_ms.find(name);
  return it == r.stage_ms.end() ? 0.0 : it->second;
}

}  // namespace

void add_bench_tables_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::vector<std::string> scenes, sets;
    std::vector<int> modes = {20, 30, 40};
    std::string out, bake_dir;
    int steps = 30, samples = 200, single_max = 300, training_poses = 0;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("tables", "the paper's Table 3 (per-stage ms) and Table 4 (frame rates) per scene and mode count");
  c->add_option("scenes", o->scenes, "scene files (TOML) whose body 0 has [body.domains]")->required();
  c->add_option("--out", o->out, "output folder (created)")->required();
  c->add_option("--bake-dir", o->bake_dir, "bake cache folder (default OUT/bakes; pareto and tables can share one)");
  c->add_option("--modes", o->modes, "modes per domain (default 20 30 40)");
  c->add_option("--steps", o->steps, "timed steps per run after one warm-up (default 30; at most 20 s)")->check(CLI::Range(1, 1000000));
  c->add_option("--samples", o->samples, "cubature budget per rule (default 200)")->check(CLI::Range(1, 1000000));
  c->add_option("--single-max-dofs", o->single_max, "skip the single-domain run above this many modes (default 300)");
  c->add_option("--training-poses", o->training_poses, "cubature training poses (default: the scene's)");
  c->add_option("--set", o->sets, "override a scene key in every scene");
  c->callback([o, &exit_code] {
    if (o->steps < 1 || o->samples < 1 || o->training_poses < 0 || o->modes.empty() ||
        *std::min_element(o->modes.begin(), o->modes.end()) < 1) {
      std::fprintf(stderr, "error: --steps, --samples and --modes must be at least 1\n");
      exit_code = 2;
      return;
    }
    std::vector<SceneDesc> bases;
    if (!load_domain_scenes(o->scenes, o->sets, bases)) {
      exit_code = 2;
      return;
    }
    const std::string bake_dir = o->bake_dir.empty() ? (fs::path(o->out) / "bakes").string() : o->bake_dir;
    if (!create_folder(bake_dir)) {
      exit_code = 4;
      return;
    }
    const auto t_all = Clock::now();
    std::set<std::string> seen;
    std::vector<TableRun> runs;
    for (const SceneDesc& base : bases) {
      const std::string name = fs::path(base.path).stem().string();
      const bool free_body = base.bodies[0].pins.empty() && base.bodies[0].attachments.empty();
      for (int r : o->modes) {
        auto run = [&](const std::string& column, MethodConfig cfg) {
          TableRun t;
          t.scene = name, t.column = column, t.method = std::string(to_string(cfg.method));
          t.cubature = cubature_column(cfg), t.modes = cfg.modes, t.table_modes = r;
          Warnings w;
          const auto t0 = Clock::now();
          auto made = World::create(configure(base, cfg, bake_dir, o->training_poses), w);
          t.build_s = std::chrono::duration<double>(Clock::now() - t0).count();
          for (const auto& s : w)
            if (seen.insert(s).second) std::fprintf(stderr, "warning: %s\n", s.c_str());
          if (!made.ok()) {
            t.note = "could not be built: " + made.error().to_string();
          } else {
            World& world = *made.value();
            t.dofs = degrees_of_freedom(world, 0);
            t.counts = cubature_counts(world, 0);
            t.vertices = world.vertex_count(0);
            if (const auto* m = world.registry().try_get<SubspaceModel>(world.entity(0))) {
              t.domains = static_cast<int>(m->domains.size());
              for (const auto& a : m->domain_assembly) t.tets += static_cast<int>(a->tets.size());
              t.tets += t.counts.interface_tets;
            }
            time_steps(world, o->steps, t);
          }
          std::fprintf(stderr, "%s r=%d %-22s dofs %4d  build %6.1f s  %9.3f ms/step%s%s\n", name.c_str(), r,
                       column.c_str(), t.dofs, t.build_s, t.ms, t.note.empty() ? "" : "  ", t.note.c_str());
          runs.push_back(t);
          return t;
        };
        MethodConfig ours;
        ours.method = BodyMethod::Multidomain, ours.cubature = "uniform", ours.modes = r, ours.samples = o->samples;
        const TableRun o_run = run("ours", ours);
        MethodConfig noint = ours;
        noint.cubature = "domain";
        run("no interface cubature", noint);
        const int single_r = o_run.dofs - (free_body ? 6 : 0);
        if (o_run.dofs <= 0) continue;
        if (single_r > o->single_max) {
          TableRun t;
          t.scene = name, t.column = "single domain", t.method = "subspace", t.cubature = "domain", t.modes = single_r;
          t.table_modes = r;
          t.note = "skipped: " + std::to_string(single_r) + " modes > --single-max-dofs " + std::to_string(o->single_max);
          std::fprintf(stderr, "%s r=%d single domain: %s\n", name.c_str(), r, t.note.c_str());
          runs.push_back(t);
        } else {
          MethodConfig single;
          single.method = BodyMethod::Subspace, single.cubature = "domain", single.modes = single_r;
          single.samples = std::max(o->samples, 2 * single_r);
          run("single domain", single);
        }
      }
    }

    // Table 3: the "ours" runs.
    std::ostringstream t3, t4, md;
    t3.precision(6), t4.precision(6);
    t3 << "scene,method,cubature,modes,dofs,vertices,tets,domains,interface_tets,interface_cubature_tets,"
          "total_cubature_tets,domain_dynamics_ms,coupling_ms,factorization_ms,reconstruction_ms,other_ms,total_ms,steps,note\n";
    md << "## Table 3: per-stage ms/step (multidomain, domain + uniform interface cubature)\n\n"
       << "| scene | modes | DoFs | interface tets | cubature tets (interface / total) | domain dynamics | coupling | "
          "factorization | full-space conversion | other | total |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for (const TableRun& r : runs) {
      if (r.column != "ours") continue;
      const double known = stage(r, "domain dynamics") + stage(r, "coupling") + stage(r, "factorization") +
                           stage(r, "reconstruction");
      const double other = std::isfinite(r.ms) ? std::max(0.0, r.ms - known) : kNaN;
      t3 << csv_safe(r.scene) << ",multidomain,uniform," << r.modes << ',' << r.dofs << ',' << r.vertices << ','
         << r.tets << ',' << r.domains << ',' << r.counts.interface_tets << ',' << r.counts.interface_samples << ','
         << r.counts.total_samples << ',' << stage(r, "domain dynamics") << ',' << stage(r, "coupling") << ','
         << stage(r, "factorization") << ',' << stage(r, "reconstruction") << ',' << other << ',' << r.ms << ','
         << r.steps << ',' << csv_safe(r.note) << '\n';
      md << "| " << r.scene << " | " << r.modes << " | " << r.dofs << " | " << r.counts.interface_tets << " | "
         << r.counts.interface_samples << " / " << r.counts.total_samples << " | " << num(stage(r, "domain dynamics"), "%.2f")
         << " | " << num(stage(r, "coupling"), "%.2f") << " | " << num(stage(r, "factorization"), "%.2f") << " | "
         << num(stage(r, "reconstruction"), "%.2f") << " | " << num(other, "%.2f") << " | " << num(r.ms, "%.2f") << " |\n";
    }
    // Table 4: frame rates side by side.
    t4 << "scene,modes_per_domain,column,method,cubature,dofs,ms_per_step,fps,steps,build_s,note\n";
    md << "\n## Table 4: frame rates (steps per second, one step per frame)\n\n"
       << "| scene | modes | single domain (same DoFs) | no interface cubature | ours |\n|---|---:|---:|---:|---:|\n";
    std::ostringstream data;
    std::map<std::pair<std::string, int>, std::map<std::string, const TableRun*>> grid;
    std::vector<std::pair<std::string, int>> order;
    for (const TableRun& r : runs) {
      const double fps = r.ms > 0 ? 1000.0 / r.ms : kNaN;
      t4 << csv_safe(r.scene) << ',' << r.table_modes << ',' << r.column << ',' << r.method
         << ',' << r.cubature << ',' << r.dofs << ',' << r.ms << ',' << fps << ',' << r.steps << ',' << r.build_s << ','
         << csv_safe(r.note) << '\n';
    }
    for (const TableRun& r : runs) {
      const auto key = std::make_pair(r.scene, r.table_modes);
      if (grid.find(key) == grid.end()) order.push_back(key);
      grid[key][r.column] = &r;
    }
    for (const auto& key : order) {
      auto fps = [&](const char* col) {
        const TableRun* r = grid[key][col];
        if (!r || !(r->ms > 0)) return std::string("–");
        return num(1000.0 / r->ms, "%.1f");
      };
      md << "| " << key.first << " | " << key.second << " | " << fps("single domain") << " | "
         << fps("no interface cubature") << " | " << fps("ours") << " |\n";
      data << '"' << key.first << " r=" << key.second << '"';
      for (const char* col : {"single domain", "no interface cubature", "ours"}) {
        const TableRun* r = grid[key][col];
        data << ' ' << (r && r->ms > 0 ? 1000.0 / r->ms : 0.0);
      }
      data << '\n';
    }
    md << "\nms/step medians on this machine; frame rate = 1000 / ms. Bakes not included.\n";
    for (const TableRun& r : runs)
      if (!r.note.empty()) md << "- " << r.scene << " " << r.column << " (r = " << r.modes << "): " << r.note << "\n";

    const fs::path out(o->out);
    for (const auto& [file, text] : {std::pair<std::string, std::string>{"table3.csv", t3.str()},
                                     {"table4.csv", t4.str()}, {"tables.md", md.str()}}) {
      if (auto st = write_file_atomic((out / file).string(), text); !st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
    std::ostringstream gp;
    gp << "set style data histograms\nset style histogram clustered gap 1\nset style fill solid 0.8 border -1\n"
       << "set logscale y\nset yrange [0.01:*]\nset grid ytics\nset ylabel 'frame rate (steps/s)'\n"
       << "set xtics rotate by -35 font ',9'\nset key top right\n"
       << "set title 'paper Table 4 on this machine: single domain vs multidomain without / with interface cubature'\n"
       << "$d << EOD\n" << data.str() << "EOD\n"
       << "plot $d using 2:xtic(1) title 'single domain, same DoFs', '' using 3 title 'no interface cubature', "
          "'' using 4 title 'ours (interface cubature)'\n";
    const std::string png = (out / "tables.png").string();
    if (!order.empty() && !draw_png(png, std::max(800, 90 * static_cast<int>(order.size()) + 300), 520, gp.str())) {
      std::fprintf(stderr, "error: gnuplot could not draw %s (is gnuplot installed?)\n", png.c_str());
      exit_code = 4;
    }
    std::printf("%s", md.str().c_str());
    std::printf("\n%s/{table3.csv,table4.csv,tables.md,tables.png} written in %.0f s\n", o->out.c_str(),
                std::chrono::duration<double>(Clock::now() - t_all).count());
  });
}

}  // namespace quilt::cli
