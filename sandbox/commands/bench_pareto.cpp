// quilt bench pareto SCENE... --out DIR [--steps N] [--quick] [--peer PEER.csv] [--bake-dir DIR]
//                   [--training-poses N] [--set k=v]...
// quilt bench pareto --replot PARETO.csv --out DIR     (redraw the chart only)
// Speed against accuracy (issue 8, DESIGN §4): each scene's body 0 (it must have [body.domains])
// is simulated in full space — the reference — and again in every configuration below, from the
// same start, for the same steps. Error = RMS over the run of every vertex's distance to the
// reference, divided by the rest bounding-box diagonal; speed = median ms/step after one warm-up
// step. Configurations (--quick: the first and last of each sweep; samples 25 and 100):
//   subspace     one domain, optimized cubature (max(200, 2r) samples), r = the scene's modes,
//                half and all of the multidomain DoFs (Table 4's "single domain with the same DoFs")
//   multidomain  the scene's domains, exact forces, r = 10, 20, 30, 40
//                domain cubature with exact interfaces (200 samples)
//                uniform / nonuniform interface cubature, 25, 50, 100, 200 samples (training
//                tolerance 0: the budget binds), and 200 samples at the scene's tolerance
//   springs      element-based domains joined by springs, k = 0.1, 1, 10, 100 × E·l̄ (l̄ mean edge)
//   twostep      rigid solve then deformation solve, exact and uniform cubature
//   auto         [body.budget] error = 3e-3, 1e-2, 3e-2 (max_modes 40, domain + uniform interface
//                cubature): the bake's own choice; charted, left out of the front, and each
//                compared in a budget table with the cheapest swept row meeting its target
// DIR/pareto.csv: one row per configuration (scene, method, cubature, config, …, pareto = 1 on the
// front: no other row of the scene is both faster and more accurate); DIR/pareto.png: log-log
// error against ms/step per scene with the front drawn. --peer adds the rows of `quilt bench peer`'s
// peer.csv (its own Neo-Hookean beam, against its own quilt full reference) as a further panel.
// Bakes are cached in DIR/bakes, one file per configuration; cubature training states are shared
// within the run (systems/bake/cubature_bake.cpp). Measured run time on 2 shared cores with
// --training-poses 20, bakes cold / cached: beam 46 s / 12 s, hammock 3.3 / 1.3 min,
// armadillo_101k (120 steps) 34 / 21 min, most of it the full-space reference (4.7 s a step) and the
// cubature training; --quick beam about 10 s. Exit codes: 0 ok, 2 bad options or scene, 3 the
// reference could not be built or failed, 4 an output could not be written. No timing asserts.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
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
#include "quilt/components/budget.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/util/hash.hpp"
#include "quilt/engine/util/profile.hpp"

namespace quilt::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

struct ParetoRow {
  std::string scene, method, cubature, config;
  int modes = 0, samples = 0, dofs = 0, cubature_tets = 0, steps = 0;
  double spring_stiffness = 0, ms_per_step = kNaN, rms_error = kNaN, max_error = kNaN, build_s = 0;
  int failed_step = -1;
  bool pareto = false;
  std::string note;
  double target = 0, predicted = 0, search_s = 0;  ///< auto rows: the budget and what its search said
};

double mean_edge_length(const TetMesh& m) {
  double sum = 0;
  long n = 0;
  static const int e[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
  for (const auto& t : m.tets)
    for (const auto& p : e) sum += (m.rest_positions.col(t[p[0]]) - m.rest_positions.col(t[p[1]])).norm(), ++n;
  return n ? sum / n : 0.0;
}

std::string config_label(const MethodConfig& c) {
  char buf[96];
  switch (c.method) {
    case BodyMethod::Full: return "reference";
    case BodyMethod::Springs: std::snprintf(buf, sizeof buf, "k=%.3g N/m, r=%d", c.spring_stiffness, c.modes); return buf;
    default: break;
  }
  if (c.budget > 0) std::snprintf(buf, sizeof buf, "auto %g", c.budget);
  else if (c.cubature == "exact") std::snprintf(buf, sizeof buf, "r=%d, exact", c.modes);
  else if (c.cubature == "domain") std::snprintf(buf, sizeof buf, "r=%d, domain cubature %d, interface exact", c.modes, c.samples);
  else if (c.tolerance == 0) std::snprintf(buf, sizeof buf, "r=%d, %s cubature %d, tol 0", c.modes, c.cubature.c_str(), c.samples);
  else std::snprintf(buf, sizeof buf, "r=%d, %s cubature %d", c.modes, c.cubature.c_str(), c.samples);
  return buf;
}

/// Runs `w` for `steps` steps, timing each; compares every step's vertices with `ref` (empty:
/// record them into it instead).
void run_config(World& w, int steps, std::vector<Mat3X>& ref, bool record, double diagonal, ParetoRow& row) {
  std::vector<double> ms;
  double sum2 = 0, worst = 0;
  long count = 0;
  for (int s = 0; s < steps; ++s) {
    const auto t0 = Clock::now();
    const StepStatus st = w.step();
    const double t = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (st.failed()) {
      row.failed_step = s;
      row.note = "step " + std::to_string(s) + " failed: " + st.message;
      break;
    }
    if (s > 0) ms.push_back(t);  // step 0 warms up: first factorization, page faults
    const Mat3X x = w.positions(0);
    if (record) {
      ref.push_back(x);
      continue;
    }
    const Mat3X& r = ref[static_cast<std::size_t>(s)];
    const double d2 = (x - r).colwise().squaredNorm().sum();
    const double dmax = (x - r).colwise().norm().maxCoeff();
    if (!std::isfinite(d2)) {
      row.failed_step = s;
      row.note = "non-finite positions at step " + std::to_string(s);
      break;
    }
    sum2 += d2, count += x.cols(), worst = std::max(worst, dmax);
  }
  row.steps = static_cast<int>(ms.size()) + (row.failed_step == 0 ? 0 : 1);
  row.ms_per_step = ms.empty() ? kNaN : median(ms);
  if (record) {
    row.rms_error = row.max_error = 0.0;
  } else if (row.failed_step < 0 && count > 0) {
    row.rms_error = std::sqrt(sum2 / count) / diagonal;
    row.max_error = worst / diagonal;
  }
}

// The full-space reference trajectory, kept with --keep-reference: most of a large scene's
// pareto time (armadillo_101k: 120 steps at ~5 s). "QUILTREF" | u64 key | u32 steps | u32 n |
// f64 ms/step | steps·3n f64 | u64 checksum. Keyed by what the reference depends on (start
// state, material, damping, pins, step, solver settings, step count), so --set of cubature keys
// reuses it; a reference from another quilt version is not detected, so the option is for
// sweeps within one build. Untrusted like any cache: sizes checked first.
constexpr char kReferenceMagic[8] = {'Q', 'U', 'I', 'L', 'T', 'R', 'E', 'F'};

bool load_reference(const std::string& path, std::uint64_t key, int steps, int n, std::vector<Mat3X>& ref,
                    double& ms_per_step) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string b = ss.str();
  const std::size_t values = static_cast<std::size_t>(steps) * 3 * static_cast<std::size_t>(n);
  const std::size_t size = 8 + 8 + 4 + 4 + 8 + 8 * values + 8;
  if (b.size() != size || b.compare(0, 8, kReferenceMagic, 8) != 0) return false;
  std::uint64_t stored_key, sum;
  std::uint32_t s32, n32;
  std::memcpy(&stored_key, b.data() + 8, 8);
  std::memcpy(&s32, b.data() + 16, 4);
  std::memcpy(&n32, b.data() + 20, 4);
  std::memcpy(&sum, b.data() + size - 8, 8);
  if (stored_key != key || s32 != static_cast<std::uint32_t>(steps) || n32 != static_cast<std::uint32_t>(n) ||
      Hasher().bytes(b.data(), size - 8).digest() != sum)
    return false;
  std::memcpy(&ms_per_step, b.data() + 24, 8);
  ref.assign(static_cast<std::size_t>(steps), Mat3X(3, n));
  for (int k = 0; k < steps; ++k)
    std::memcpy(ref[k].data(), b.data() + 32 + 8 * static_cast<std::size_t>(k) * 3 * n, 8 * 3 * static_cast<std::size_t>(n));
  for (const Mat3X& x : ref)
    if (!x.allFinite()) return false;
  return true;
}

void save_reference(const std::string& path, std::uint64_t key, const std::vector<Mat3X>& ref, double ms_per_step) {
  std::string b(kReferenceMagic, 8);
  const std::uint32_t steps = static_cast<std::uint32_t>(ref.size());
  const std::uint32_t n = ref.empty() ? 0u : static_cast<std::uint32_t>(ref[0].cols());
  b.append(reinterpret_cast<const char*>(&key), 8);
  b.append(reinterpret_cast<const char*>(&steps), 4);
  b.append(reinterpret_cast<const char*>(&n), 4);
  b.append(reinterpret_cast<const char*>(&ms_per_step), 8);
  for (const Mat3X& x : ref) b.append(reinterpret_cast<const char*>(x.data()), 8 * static_cast<std::size_t>(x.size()));
  const std::uint64_t sum = Hasher().bytes(b.data(), b.size()).digest();
  b.append(reinterpret_cast<const char*>(&sum), 8);
  if (auto st = write_file_atomic(path, b); !st.ok())
    std::fprintf(stderr, "warning: reference not kept: %s\n", st.error().to_string().c_str());
}

std::vector<MethodConfig> sweep(int r0, int same_dofs, double edge_stiffness, bool quick) {
  auto pick = [quick](std::vector<double> v) {
    if (quick && v.size() > 2) v = {v.front(), v.back()};
    return v;
  };
  std::vector<MethodConfig> out;
  auto add = [&](BodyMethod m, const std::string& cub, int r, int samples, double k) {
    MethodConfig c;
    c.method = m, c.cubature = cub, c.modes = r, c.samples = samples, c.spring_stiffness = k;
    out.push_back(c);
  };
  std::vector<double> single = {double(r0), double(std::max(r0, same_dofs / 2)), double(same_dofs)};
  single.erase(std::unique(single.begin(), single.end()), single.end());
  // One domain's rule fits r force components: give it at least 2r elements.
  for (double r : pick(single))
    add(BodyMethod::Subspace, "domain", int(r), std::max(200, 2 * int(r)), 0);
  for (double r : pick({10, 20, 30, 40})) add(BodyMethod::Multidomain, "exact", int(r), 200, 0);
  add(BodyMethod::Multidomain, "domain", r0, 200, 0);
  // The sample sweep fits each rule to tolerance 0 so that the budget, not the default 2%
  // training-error target, decides how many elements it keeps; the last row is the default rule.
  for (const char* cub : {"uniform", "nonuniform"}) {
    // --quick stops at 100: the greedy fit's cost grows faster than the budget (200: 15 s).
    for (double n : quick ? std::vector<double>{25, 100} : std::vector<double>{25, 50, 100, 200}) {
      add(BodyMethod::Multidomain, cub, r0, int(n), 0);
      out.back().tolerance = 0.0;
    }
    add(BodyMethod::Multidomain, cub, r0, 200, 0);
  }
  for (double f : pick({0.1, 1, 10, 100})) {
    add(BodyMethod::Springs, "exact", r0, 0, f * edge_stiffness);
  }
  add(BodyMethod::TwoStep, "exact", r0, 200, 0);
  add(BodyMethod::TwoStep, "uniform", r0, 200, 0);
  // auto: the scene's domains under an error budget, up to 40 modes a domain (the sweep's largest).
  for (double target : quick ? std::vector<double>{1e-2} : std::vector<double>{3e-3, 1e-2, 3e-2}) {
    add(BodyMethod::Multidomain, "uniform", 40, 200, 0);
    out.back().budget = target;
  }
  return out;
}

void mark_front(std::vector<ParetoRow>& rows, std::size_t begin) {
  for (std::size_t i = begin; i < rows.size(); ++i) {
    ParetoRow& a = rows[i];
    if (a.method == "full" || a.method == "auto" || !(a.rms_error > 0) || !(a.ms_per_step > 0)) continue;
    a.pareto = true;
    for (std::size_t j = begin; j < rows.size() && a.pareto; ++j) {
      const ParetoRow& b = rows[j];
      if (j == i || b.method == "full" || b.method == "auto" || !(b.rms_error > 0) || !(b.ms_per_step > 0)) continue;
      if (b.ms_per_step <= a.ms_per_step && b.rms_error <= a.rms_error &&
          (b.ms_per_step < a.ms_per_step || b.rms_error < a.rms_error))
        a.pareto = false;
    }
  }
}

/// peer.csv of `quilt bench peer`: method,config,ms_per_step,rms_error_over_diagonal,...
bool read_peer(const std::string& path, std::vector<ParetoRow>& rows, std::string& error) {
  std::ifstream in(path);
  if (!in) {
    error = path + ": cannot be read";
    return false;
  }
  std::string line;
  std::getline(in, line);
  if (line.rfind("method,config,ms_per_step,rms_error_over_diagonal", 0) != 0) {
    error = path + ":1: not a peer.csv of `quilt bench peer` (header '" + line + "')";
    return false;
  }
  for (int n = 2; std::getline(in, line); ++n) {
    const std::vector<std::string> f = split_csv_line(line);
    if (f.size() < 4) {
      error = path + ":" + std::to_string(n) + ": fewer than 4 fields";
      return false;
    }
    ParetoRow r;
    r.scene = "peer beam";
    r.method = f[0].rfind("quilt ", 0) == 0 ? f[0].substr(6) : f[0];
    r.cubature = "exact";
    r.config = f[1];
    try {
      r.ms_per_step = std::stod(f[2]);
      r.rms_error = std::stod(f[3]);
    } catch (const std::exception&) {
      error = path + ":" + std::to_string(n) + ": ms_per_step or rms_error_over_diagonal is not a number";
      return false;
    }
    r.note = "from quilt bench peer (its Neo-Hookean beam, its own full reference)";
    rows.push_back(r);
  }
  return true;
}

std::string fmt_ms(double ms) {
  char buf[32];
  std::snprintf(buf, sizeof buf, ms < 10 ? "%.2f ms" : "%.0f ms", ms);
  return buf;
}

/// Rows of a pareto.csv this command wrote (for --replot): the columns the chart needs.
bool read_pareto_csv(const std::string& path, std::vector<ParetoRow>& rows, std::vector<std::string>& scenes,
                     std::string& error) {
  std::ifstream in(path);
  if (!in) {
    error = path + ": cannot be read";
    return false;
  }
  std::string line;
  std::getline(in, line);
  const std::vector<std::string> header = split_csv_line(line);
  auto col = [&](const char* name) {
    for (std::size_t i = 0; i < header.size(); ++i)
      if (header[i] == name) return static_cast<int>(i);
    return -1;
  };
  const int c_scene = col("scene"), c_method = col("method"), c_cub = col("cubature"), c_config = col("config"),
            c_ms = col("ms_per_step"), c_err = col("rms_error_over_diagonal"), c_front = col("pareto");
  if (std::min({c_scene, c_method, c_cub, c_config, c_ms, c_err, c_front}) < 0) {
    error = path + ":1: not a pareto.csv of `quilt bench pareto` (missing columns)";
    return false;
  }
  for (int n = 2; std::getline(in, line); ++n) {
    const std::vector<std::string> f = split_csv_line(line);
    if (f.size() != header.size()) {
      error = path + ":" + std::to_string(n) + ": " + std::to_string(f.size()) + " fields, the header has " +
              std::to_string(header.size());
      return false;
    }
    ParetoRow r;
    r.scene = f[c_scene], r.method = f[c_method], r.cubature = f[c_cub], r.config = f[c_config];
    r.ms_per_step = std::strtod(f[c_ms].c_str(), nullptr);
    r.rms_error = std::strtod(f[c_err].c_str(), nullptr);
    r.pareto = f[c_front] == "1";
    if (std::find(scenes.begin(), scenes.end(), r.scene) == scenes.end()) scenes.push_back(r.scene);
    rows.push_back(r);
  }
  return true;
}

std::string gp_escape(std::string s) {
  for (char& c : s)
    if (c == '\'' || c == '"') c = ' ';
  return s;
}

std::string chart(const std::vector<ParetoRow>& rows, const std::vector<std::string>& scenes) {
  const std::vector<std::pair<std::string, std::string>> series = {
      {"subspace", "subspace (1 domain, cubature)"},
      {"multidomain/exact", "multidomain exact"},
      {"multidomain/domain", "multidomain, domain cubature"},
      {"multidomain/uniform", "multidomain, uniform cubature"},
      {"multidomain/nonuniform", "multidomain, non-uniform cubature"},
      {"springs", "springs"},
      {"twostep", "two-step"},
      {"auto", "auto (error budget 3e-3, 1e-2, 3e-2)"},
      {"peer", "Bullet (bench peer)"}};
  auto key_of = [](const ParetoRow& r) {
    if (r.scene == "peer beam" && r.method.rfind("bullet", 0) == 0) return std::string("peer");
    if (r.method == "multidomain") return "multidomain/" + r.cubature;
    return r.method;
  };
  std::ostringstream gp;
  const int n = static_cast<int>(scenes.size());
  const int cols = n >= 2 ? 2 : 1, lines = (n + cols - 1) / cols;
  gp << "set multiplot layout " << lines << "," << cols << "\n"
     << "set logscale xy\nset grid\nset format y '10^{%L}'\nset key outside bottom center horizontal maxcols 3 font ',8' samplen 1.5\n"
     << "set xlabel 'ms per step (median)'\nset ylabel 'RMS vertex error / bbox diagonal'\n"
     ;
  for (const std::string& scene : scenes) {
    gp << "unset arrow\nunset label\n";
    gp << "set title '" << gp_escape(scene) << "'\n";
    double x0 = 1e300, x1 = 0, y0 = 1e300, y1 = 0;
    for (const ParetoRow& r : rows) {
      if (r.scene != scene || !(r.ms_per_step > 0)) continue;
      x0 = std::min(x0, r.ms_per_step), x1 = std::max(x1, r.ms_per_step);
      if (r.rms_error > 0) y0 = std::min(y0, r.rms_error), y1 = std::max(y1, r.rms_error);
    }
    if (x1 > 0) gp << "set xrange [" << x0 / 1.6 << ":" << x1 * 1.6 << "]\n";
    if (y1 > 0) gp << "set yrange [" << y0 / 2.5 << ":" << y1 * 2.5 << "]\n";
    std::string plot = "plot ";
    int k = 0;
    for (std::size_t s = 0; s < series.size(); ++s) {
      std::ostringstream block;
      for (const ParetoRow& r : rows)
        if (r.scene == scene && key_of(r) == series[s].first && r.rms_error > 0 && r.ms_per_step > 0)
          block << r.ms_per_step << ' ' << r.rms_error << '\n';
      if (block.str().empty()) continue;
      gp << "$s" << s << " << EOD\n" << block.str() << "EOD\n";
      plot += std::string(k++ ? ", " : "") + "$s" + std::to_string(s) + " using 1:2 with points pt " +
              std::to_string(s + 4) + " ps 1.6 lc " + std::to_string(s + 1) + " title '" + series[s].second + "'";
    }
    std::vector<const ParetoRow*> front;
    for (const ParetoRow& r : rows)
      if (r.scene == scene && r.pareto) front.push_back(&r);
    std::sort(front.begin(), front.end(), [](auto* a, auto* b) { return a->ms_per_step < b->ms_per_step; });
    if (!front.empty()) {
      gp << "$front << EOD\n";
      for (const ParetoRow* r : front) gp << r->ms_per_step << ' ' << r->rms_error << '\n';
      gp << "EOD\n";
      plot += ", $front using 1:2 with steps lw 1.5 lc rgb '#444444' dt 2 title 'Pareto front'";
    }
    for (const ParetoRow& r : rows)
      if (r.scene == scene && r.method == "full" && r.ms_per_step > 0)
        gp << "set arrow from " << r.ms_per_step << ", graph 0 to " << r.ms_per_step
           << ", graph 1 nohead dt 3 lc rgb '#aa0000'\nset label 'full space " << fmt_ms(r.ms_per_step) << "' at "
           << r.ms_per_step << ", graph 0.05 right offset -0.5,0 font ',8' tc rgb '#aa0000'\n";
    gp << (k ? plot : std::string("plot NaN notitle")) << "\n";
  }
  gp << "unset multiplot\n";
  return gp.str();
}

bool draw_pareto(const std::vector<ParetoRow>& rows, const std::vector<std::string>& scenes, const std::string& png) {
  const int panels = static_cast<int>(scenes.size());
  if (draw_png(png, panels >= 2 ? 1300 : 700, 600 * ((panels + 1) / 2), chart(rows, scenes))) return true;
  std::fprintf(stderr, "error: gnuplot could not draw %s (is gnuplot installed?)\n", png.c_str());
  return false;
}

}  // namespace

void add_bench_pareto_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::vector<std::string> scenes, sets;
    std::string out, peer, bake_dir, replot;
    int steps = 0, training_poses = 0;
    std::vector<std::string> only;
    bool keep_reference = false;
    std::string training = "reduced";
    bool quick = false;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("pareto", "error against full space vs ms/step for every method configuration (CSV + PNG)");
  c->add_option("scenes", o->scenes, "scene files (TOML) whose body 0 has [body.domains]");
  c->add_option("--out", o->out, "output folder (created)")->required();
  c->add_option("--bake-dir", o->bake_dir, "bake cache folder (default OUT/bakes; pareto and tables can share one)");
  c->add_option("--steps", o->steps, "steps per run (default: each scene's [simulation] steps)")->check(CLI::Range(1, 1000000));
  c->add_option("--set", o->sets, "override a scene key in every scene (e.g. body.armadillo.mesh=PATH)");
  c->add_option("--training-poses", o->training_poses, "cubature training poses (default: the scene's)")->check(CLI::Range(1, 100000));
  c->add_option("--training", o->training, "cubature training poses from the reduced model or full space")
      ->check(CLI::IsMember({"reduced", "full_space"}));
  c->add_flag("--keep-reference", o->keep_reference,
              "keep the full-space reference in the bake folder and reuse it (same scene, overrides, steps)");
  c->add_option("--only", o->only, "run only these configurations besides the reference (tags as in the bake names, "
                                   "e.g. multidomain-r20-uniform200)");
  c->add_option("--peer", o->peer, "peer.csv of `quilt bench peer` to draw as a further panel");
  c->add_flag("--quick", o->quick, "two points per sweep");
  c->add_option("--replot", o->replot, "redraw OUT/pareto.png from a pareto.csv this command wrote (no simulation)");
  c->callback([o, &exit_code] {
    if (!o->replot.empty()) {
      std::vector<ParetoRow> rows;
      std::vector<std::string> scenes;
      std::string err;
      if (!o->scenes.empty() || !read_pareto_csv(o->replot, rows, scenes, err)) {
        std::fprintf(stderr, "error: %s\n", o->scenes.empty() ? err.c_str() : "--replot takes no scene files");
        exit_code = 2;
        return;
      }
      if (!create_folder(o->out) || !draw_pareto(rows, scenes, (fs::path(o->out) / "pareto.png").string())) exit_code = 4;
      return;
    }
    if (o->scenes.empty()) {
      std::fprintf(stderr, "error: bench pareto needs scene files (or --replot CSV)\n");
      exit_code = 2;
      return;
    }
    if (o->steps < 0 || o->training_poses < 0) {
      std::fprintf(stderr, "error: --steps and --training-poses must be positive\n");
      exit_code = 2;
      return;
    }
    std::vector<SceneDesc> bases;
    if (!load_domain_scenes(o->scenes, o->sets, bases)) {
      exit_code = 2;
      return;
    }
    std::vector<ParetoRow> peer_rows;
    if (!o->peer.empty()) {
      std::string err;
      if (!read_peer(o->peer, peer_rows, err)) {
        std::fprintf(stderr, "error: %s\n", err.c_str());
        exit_code = 2;
        return;
      }
    }
    const std::string bake_dir = o->bake_dir.empty() ? (fs::path(o->out) / "bakes").string() : o->bake_dir;
    if (!create_folder(bake_dir)) {
      exit_code = 4;
      return;
    }
    std::vector<ParetoRow> rows;
    std::vector<std::string> scene_names;
    std::set<std::string> seen;
    const auto t_all = Clock::now();
    for (std::size_t i = 0; i < bases.size(); ++i) {
      const SceneDesc& base = bases[i];
      const std::string name = fs::path(base.path).stem().string();
      scene_names.push_back(name);
      const int steps = o->steps > 0 ? o->steps : std::max(2, base.settings.steps);
      const std::size_t first = rows.size();
      const auto t_scene = Clock::now();
      auto build = [&](const MethodConfig& cfg, ParetoRow& row) -> std::unique_ptr<World> {
        row.scene = name, row.method = cfg.budget > 0 ? "auto" : std::string(to_string(cfg.method));
        row.cubature = cubature_column(cfg), row.target = cfg.budget;
        row.config = config_label(cfg), row.modes = cfg.method == BodyMethod::Full ? 0 : cfg.modes;
        row.samples = cfg.cubature == "exact" ? 0 : cfg.samples, row.spring_stiffness = cfg.spring_stiffness;
        Warnings w;
        const auto t0 = Clock::now();
        SceneDesc configured = configure(base, cfg, bake_dir, o->training_poses,
                                         o->training == "full_space" ? TrainingSource::FullSpace : TrainingSource::Reduced);
        // A budget on protocol = "scene" then measures the run these rows measure.
        configured.settings.steps = steps;
        auto r = World::create(configured, w);
        row.build_s = seconds_since(t0);
        for (const auto& s : w)
          if (seen.insert(s).second) std::fprintf(stderr, "warning: %s\n", s.c_str());
        if (!r.ok()) {
          row.note = "could not be built: " + r.error().to_string();
          return nullptr;
        }
        auto world = std::move(r.value());
        if (const auto* bud = world->registry().try_get<BudgetReport>(world->entity(0))) {
          std::string modes;
          for (int m : bud->modes) modes += (modes.empty() ? "" : " ") + std::to_string(m);
          char buf[160];
          std::snprintf(buf, sizeof buf, " [%s] n=%d tol=%.3g", modes.c_str(), bud->newton_iterations, bud->cubature_tolerance);
          row.config += buf;
          row.predicted = bud->predicted_error, row.search_s = bud->search_seconds;
          if (!bud->cubature) row.cubature = "exact";
        }
        row.dofs = degrees_of_freedom(*world, 0);
        row.cubature_tets = cubature_counts(*world, 0).total_samples;
        return world;
      };
      // The reference first: full space, every vertex recorded.
      MethodConfig full;
      full.method = BodyMethod::Full;
      ParetoRow ref_row;
      auto ref_world = build(full, ref_row);
      if (!ref_world) {
        std::fprintf(stderr, "error: %s: %s\n", name.c_str(), ref_row.note.c_str());
        exit_code = 3;
        return;
      }
      const TetMesh& mesh = ref_world->registry().get<TetMesh>(ref_world->entity(0));
      const Vec3 lo = mesh.rest_positions.rowwise().minCoeff(), hi = mesh.rest_positions.rowwise().maxCoeff();
      const double diagonal = (hi - lo).norm();
      const double edge_stiffness = base.bodies[0].material.youngs_modulus * mean_edge_length(mesh);
      std::vector<Mat3X> ref;
      ref.reserve(static_cast<std::size_t>(steps));
      // What the reference depends on, not the scene text (a --set of cubature keys keeps it):
      // start state, material, damping, pin boxes, step and solver settings.
      Hasher ref_hash;
      {
        const BodyDesc& body = base.bodies[0];
        const WorldSettings& ws = base.settings;
        ref_hash.matrix(ref_world->positions(0)).matrix(ref_world->velocities(0)).value(steps);
        ref_hash.value(static_cast<int>(body.material.model)).value(body.material.youngs_modulus);
        ref_hash.value(body.material.poisson_ratio).value(body.material.density);
        ref_hash.value(body.damping.alpha).value(body.damping.beta);
        for (const PinDesc& p : body.pins) ref_hash.matrix(p.box_min).matrix(p.box_max);
        ref_hash.value(ws.dt).matrix(ws.gravity).value(ws.newton_tolerance).value(ws.newton_iterations);
        ref_hash.value(ws.line_search).value(static_cast<int>(ws.linear_solver));
      }
      const std::uint64_t ref_key = ref_hash.digest();
      const std::string ref_path = (fs::path(bake_dir) / (name + ".reference.qref")).string();
      double kept_ms = 0.0;
      if (o->keep_reference && load_reference(ref_path, ref_key, steps, ref_world->vertex_count(0), ref, kept_ms)) {
        std::fprintf(stderr, "%s: full-space reference kept in %s\n", name.c_str(), ref_path.c_str());
        ref_row.steps = steps, ref_row.ms_per_step = kept_ms, ref_row.rms_error = ref_row.max_error = 0.0;
      } else {
        std::fprintf(stderr, "%s: full-space reference, %d steps ...\n", name.c_str(), steps);
        run_config(*ref_world, steps, ref, true, diagonal, ref_row);
        if (o->keep_reference && ref_row.failed_step < 0) save_reference(ref_path, ref_key, ref, ref_row.ms_per_step);
      }
      ref_world.reset();
      if (ref_row.failed_step >= 0) {
        std::fprintf(stderr, "error: %s: the full-space reference failed: %s\n", name.c_str(), ref_row.note.c_str());
        exit_code = 3;
        return;
      }
      std::fprintf(stderr, "%s: reference %.1f ms/step\n", name.c_str(), ref_row.ms_per_step);
      rows.push_back(ref_row);
      // The scene's own multidomain DoFs decide the single domain's "same DoFs" mode count.
      const int r0 = base.bodies[0].basis.modes;
      int same_dofs = r0;
      {
        MethodConfig md;
        md.method = BodyMethod::Multidomain, md.modes = r0;
        ParetoRow probe;
        // One free domain adds its own 6 rigid DoFs; a pinned one is anchored and adds none.
        const int rigid = base.bodies[0].pins.empty() && base.bodies[0].attachments.empty() ? 6 : 0;
        if (auto w = build(md, probe)) same_dofs = std::max(r0, degrees_of_freedom(*w, 0) - rigid);
      }
      for (const MethodConfig& cfg : sweep(r0, same_dofs, edge_stiffness, o->quick)) {
        if (!o->only.empty() && std::find(o->only.begin(), o->only.end(), config_tag(cfg)) == o->only.end()) continue;
        ParetoRow row;
        auto world = build(cfg, row);
        if (world) run_config(*world, steps, ref, false, diagonal, row);
        std::fprintf(stderr, "%s: %-12s %-44s build %6.1f s  %9.3f ms/step  error %.3e%s%s\n", name.c_str(),
                     row.method.c_str(), row.config.c_str(), row.build_s, row.ms_per_step, row.rms_error,
                     row.note.empty() ? "" : "  ", row.note.c_str());
        rows.push_back(row);
      }
      mark_front(rows, first);
      // The budget table: each auto row against the cheapest other row meeting its target.
      for (std::size_t i = first; i < rows.size(); ++i) {
        const ParetoRow& a = rows[i];
        if (a.method != "auto") continue;
        const ParetoRow* best = nullptr;
        for (std::size_t j = first; j < rows.size(); ++j) {
          const ParetoRow& b = rows[j];
          if (b.method == "auto" || b.method == "full" || !(b.rms_error <= a.target) || !(b.ms_per_step > 0)) continue;
          if (!best || b.ms_per_step < best->ms_per_step) best = &b;
        }
        std::fprintf(stderr, "%s: budget %.0e: error %.3e (%.2f x target; predicted %.3e), %.3f ms/step", name.c_str(),
                     a.target, a.rms_error, a.rms_error / a.target, a.predicted, a.ms_per_step);
        if (best)
          std::fprintf(stderr, " vs %.3f ms (%.2f x) for %s %s; search %.1f s\n", best->ms_per_step,
                       a.ms_per_step / best->ms_per_step, best->method.c_str(), best->config.c_str(), a.search_s);
        else
          std::fprintf(stderr, "; no other configuration meets the target; search %.1f s\n", a.search_s);
      }
      std::fprintf(stderr, "%s: %.0f s\n", name.c_str(), seconds_since(t_scene));
    }
    if (!peer_rows.empty()) {
      const std::size_t first = rows.size();
      rows.insert(rows.end(), peer_rows.begin(), peer_rows.end());
      for (std::size_t i = first; i < rows.size(); ++i)
        if (rows[i].rms_error == 0.0) rows[i].method = "full";  // the peer run's own reference
      mark_front(rows, first);
      scene_names.push_back("peer beam");
    }

    std::ostringstream csv;
    csv.precision(8);
    csv << "scene,method,cubature,config,modes,samples,spring_stiffness,dofs,cubature_tets,ms_per_step,"
           "rms_error_over_diagonal,max_error_over_diagonal,steps,failed_step,build_s,pareto,note\n";
    for (const ParetoRow& r : rows)
      csv << csv_safe(r.scene) << ',' << csv_safe(r.method) << ',' << r.cubature << ',' << csv_safe(r.config) << ','
          << r.modes << ',' << r.samples << ',' << r.spring_stiffness << ',' << r.dofs << ',' << r.cubature_tets << ','
          << r.ms_per_step << ',' << r.rms_error << ',' << r.max_error << ',' << r.steps << ',' << r.failed_step << ','
          << r.build_s << ',' << (r.pareto ? 1 : 0) << ',' << csv_safe(r.note) << '\n';
    const std::string csv_path = (fs::path(o->out) / "pareto.csv").string();
    if (auto st = write_file_atomic(csv_path, csv.str()); !st.ok()) {
      std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
      exit_code = 4;
    }
    const std::string png = (fs::path(o->out) / "pareto.png").string();
    if (!draw_pareto(rows, scene_names, png)) exit_code = 4;
    std::printf("%-12s %-12s %-11s %-44s %6s %9s %11s %11s %s\n", "scene", "method", "cubature", "config", "dofs",
                "ms/step", "rms/diag", "max/diag", "front");
    for (const ParetoRow& r : rows)
      std::printf("%-12s %-12s %-11s %-44s %6d %9.3f %11.3e %11.3e %s%s%s\n", r.scene.c_str(), r.method.c_str(),
                  r.cubature.c_str(), r.config.c_str(), r.dofs, r.ms_per_step, r.rms_error, r.max_error,
                  r.pareto ? "*" : "", r.note.empty() ? "" : "  ", r.note.c_str());
    std::printf("\n%s and %s written in %.0f s\n", csv_path.c_str(), png.c_str(), seconds_since(t_all));
  });
}

}  // namespace quilt::cli
