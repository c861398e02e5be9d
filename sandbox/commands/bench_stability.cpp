// quilt bench stability --out DIR [--quick]
// Where the methods break (paper §7 "Limitations": StVK, explicit fictitious forces and one
// Newton step make the system unstable under fast rotation or large deformation). Four parts,
// each written to DIR as CSV (and a gnuplot PNG where there is a chart), all atomically:
//  a. stability_map.csv/.png — the paper's clamped beam (1 × 0.1 × 0.1 m, StVK ν = 0.35,
//     ρ = 1000, gravity; cut at x = 0.5 for the domain methods, springs at 1e6 N/m) for each
//     method over time steps h × Young's moduli E, 1 s each. A cell is unstable when a step
//     fails (non-finite state, failed factorization, energy jump), the tip leaves a box of
//     10 beam lengths, or — full space — Newton stops short of its tolerance in more than 10%
//     of the steps; the first failing time is recorded.
//  b. spin.csv/.png — a free two-domain bar (no gravity) spun about an axis across it at
//     ω = 2 … 40 rad/s, 1 s at h = 1/60: multidomain with the paper's one Newton step, with 3
//     Newton iterations, and with the exact floating-frame inertia, against full space at h/16
//     (DESIGN §4: full space at the same h is far from converged when spinning; it is listed too).
//     Bar length error, tip error and angular momentum |L(1 s)|/|L(0)|.
//  c. large_deformation.csv — the beam squashed to 20% of its length (set_state) or hit by a
//     40 m/s velocity ramp towards its clamp, no gravity, 2 s at h = 1/60, StVK and stable
//     Neo-Hookean: does each method come back to rest, how many steps clamp elements.
//  d. condition.csv/.png — the 2-norm condition number of the unified matrix A (SPD: ratio of
//     extreme eigenvalues) every few steps of the multidomain beam, of its rigid/deformation
//     decoupled blocks (what the two-step scheme solves), against the paper's 1e8–1e9 and 1e3–1e4.
// Typical run time on 2 shared cores: about 5–6 minutes (20 × 4 × 4 cells, 5 h × 7 E grid); --quick
// (10 × 2 × 2 cells, 3 × 3 grid, shorter runs) about 15 s. Exit codes: 0 ok, 2 bad options,
// 3 a world could not be built, 4 an output could not be written. No assertion on timings.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <unistd.h>
#include <vector>

#include <Eigen/Eigenvalues>

#include "commands/bench_output.hpp"
#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/util/profile.hpp"

namespace quilt::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

const double kNaN = std::numeric_limits<double>::quiet_NaN();

/// One beam or bar scene, built programmatically (the idea of tests/support/domain_scenes).
struct BeamSpec {
  std::string tag;                    ///< distinct per bake (names the bake cache file)
  Vec3 size = Vec3(1.0, 0.1, 0.1);    ///< m
  std::array<int, 3> cells = {20, 4, 4};
  BodyMethod method = BodyMethod::Full;
  MaterialModel model = MaterialModel::StVK;
  double youngs = 1e7, poisson = 0.35, density = 1000.0;
  double dt = 1.0 / 60.0;
  Vec3 gravity = Vec3(0.0, 0.0, -9.81);
  bool clamped = true;
  int modes = 20;
  double spring_stiffness = 1e6;      ///< N/m (method springs)
  int newton_iterations = 0;          ///< 0: the method's default
  InertiaModel inertia = InertiaModel::Paper;
  TangentModel tangent = TangentModel::Auto;
  AngularMomentum momentum = AngularMomentum::Conserve;
  double max_turn = WorldSettings{}.max_turn;  ///< [solver] max_turn (0: one step of h, whatever the spin)
  Vec3 angular_velocity = Vec3::Zero();
  std::string bake_dir;
};

SceneDesc make_scene(const BeamSpec& s) {
  SceneDesc scene;
  scene.path = "stability_" + s.tag + ".toml";
  scene.bake_dir = s.bake_dir;
  scene.settings.dt = s.dt;
  scene.settings.gravity = s.gravity;
  scene.settings.newton_iterations = s.newton_iterations;
  scene.settings.inertia = s.inertia;
  scene.settings.tangent = s.tangent;
  scene.settings.angular_momentum = s.momentum;
  scene.settings.max_turn = s.max_turn;
  scene.settings.reconstruct = ReconstructMode::Probes;  // positions() reconstructs on demand
  BodyDesc b;
  b.name = "beam";
  b.mesh.generated_box = true;
  b.mesh.box_size = s.size;
  b.mesh.box_cells = s.cells;
  b.method = s.method;
  b.material.model = s.model;
  b.material.youngs_modulus = s.youngs;
  b.material.poisson_ratio = s.poisson;
  b.material.density = s.density;
  b.spring_stiffness = s.spring_stiffness;
  if (s.method == BodyMethod::Multidomain || s.method == BodyMethod::TwoStep || s.method == BodyMethod::Springs) {
    b.has_domains = true;
    b.partition.method = PartitionMethod::Planes;
    b.partition.planes.push_back(Eigen::Vector4d(1.0, 0.0, 0.0, 0.5 * s.size.x()));
  }
  b.basis.modes = s.modes;
  if (s.clamped) b.pins.push_back({Vec3(-1e-6, -1.0, -1.0), Vec3(1e-6, 1.0, 1.0)});
  b.probes.push_back({"tip", Vec3(s.size.x(), s.size.y() / 2, s.size.z() / 2)});
  b.probes.push_back({"root", Vec3(0.0, s.size.y() / 2, s.size.z() / 2)});
  b.initial.angular_velocity = s.angular_velocity;
  scene.bodies.push_back(b);
  return scene;
}

/// Thrown (and caught in the command) when a world cannot be built: exit code 3.
struct SetupError {
  std::string message;
};

std::set<std::string>& seen_warnings() {
  static std::set<std::string> s;
  return s;
}

std::unique_ptr<World> build(const BeamSpec& spec) {
  Warnings w;
  auto r = World::create(make_scene(spec), w);
  for (const auto& s : w)  // the same warning from every cell of a grid: print it once
    if (seen_warnings().insert(s).second) std::fprintf(stderr, "warning: %s\n", s.c_str());
  if (!r.ok()) throw SetupError{spec.tag + ": " + r.error().to_string()};
  return std::move(r.value());
}

std::string method_name(BodyMethod m) { return std::string(to_string(m)); }


std::string fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, f, v);
  return buf;
}


Vec3 probe(const World& w, int i) { return w.probe_samples()[static_cast<std::size_t>(i)].position; }

Vec3 angular_momentum(World& w) {
  const Mat3X x = w.positions(0), v = w.velocities(0);
  const VecX& m = w.registry().get<FemModel>(w.entity(0)).vertex_mass;
  const Vec3 c = x * m / m.sum();
  Vec3 L = Vec3::Zero();
  for (Eigen::Index k = 0; k < x.cols(); ++k) L += m[k] * (x.col(k) - c).cross(v.col(k));
  return L;
}

/// Tets whose deformed volume is not positive.
int inverted_tets(World& w) {
  const TetMesh& mesh = w.registry().get<TetMesh>(w.entity(0));
  const Mat3X x = w.positions(0);
  int n = 0;
  for (const auto& t : mesh.tets) {
    Mat3 D;
    D << x.col(t[1]) - x.col(t[0]), x.col(t[2]) - x.col(t[0]), x.col(t[3]) - x.col(t[0]);
    if (!(D.determinant() > 0.0)) ++n;
  }
  return n;
}

// --- a. stability map ------------------------------------------------------------------------

struct MapCell {
  BodyMethod method = BodyMethod::Full;
  double h = 0, E = 0;
  bool stable = true;
  double fail_time = kNaN;
  double max_tip = 0;
  std::int64_t unconverged = 0, clamped = 0, steps = 0;
  std::string reason;
};

MapCell run_map_cell(BeamSpec spec, double T) {
  MapCell c;
  c.method = spec.method, c.h = spec.dt, c.E = spec.youngs;
  auto world = build(spec);
  const Vec3 tip0 = probe(*world, 0);
  const Mat3X X = world->positions(0);
  const double L = spec.size.x();
  const int n = static_cast<int>(std::lround(T / spec.dt));
  double first_unconverged = kNaN;
  for (int s = 0; s < n; ++s) {
    const StepStatus st = world->step();
    const double t = (s + 1) * spec.dt;
    if (st.failed()) {
      c.stable = false, c.fail_time = t, c.reason = st.message;
      break;
    }
    if (st.has(StepFlag::NewtonNotConverged) && std::isnan(first_unconverged)) first_unconverged = t;
    const double d = (probe(*world, 0) - tip0).norm();
    const double far = (world->positions(0) - X).colwise().norm().maxCoeff();
    if (!std::isfinite(d) || !std::isfinite(far) || far > 10.0 * L) {
      c.stable = false, c.fail_time = t, c.reason = "a vertex left the 10 L box (no step failure reported)";
      break;
    }
    c.max_tip = std::max(c.max_tip, d);
  }
  const WorldStats& ws = world->stats();
  c.unconverged = ws.unconverged_steps, c.clamped = ws.clamped_steps, c.steps = ws.steps;
  if (c.stable && spec.method == BodyMethod::Full && c.unconverged > n / 10) {
    c.stable = false, c.fail_time = first_unconverged;
    c.reason = "Newton unconverged in " + std::to_string(c.unconverged) + " of " + std::to_string(n) + " steps";
  }
  return c;
}

// --- b. spinning bar -------------------------------------------------------------------------

struct SpinRow {
  std::string variant;
  double omega = 0;
  bool failed = false;
  double fail_time = kNaN;
  double rms_length_error = kNaN, max_length_error = kNaN, rms_tip_error = kNaN;
  double final_length = kNaN, L_ratio = kNaN;
  std::string reason;
};

struct Trace {
  std::vector<double> length;  // per step of h
  std::vector<Vec3> tip;
};

/// Steps `steps` samples of `sub` steps each; stops at the first failure.
SpinRow run_spin(World& w, const std::string& variant, double omega, int steps, int sub, double h, Trace& tr) {
  SpinRow r;
  r.variant = variant, r.omega = omega;
  const double L0 = angular_momentum(w).norm();
  for (int s = 0; s < steps && !r.failed; ++s) {
    for (int k = 0; k < sub; ++k) {
      const StepStatus st = w.step();
      if (st.failed()) {
        r.failed = true, r.fail_time = (s + 1) * h, r.reason = st.message;
        break;
      }
    }
    if (r.failed) break;
    const Vec3 a = probe(w, 1), b = probe(w, 0);
    tr.length.push_back((b - a).norm());
    tr.tip.push_back(b);
  }
  if (!tr.length.empty()) r.final_length = tr.length.back();
  if (!r.failed) r.L_ratio = angular_momentum(w).norm() / L0;
  return r;
}

void compare_spin(SpinRow& r, const Trace& tr, const Trace& ref, double L) {
  const std::size_t n = std::min(tr.length.size(), ref.length.size());
  if (n == 0) return;
  double s2 = 0, mx = 0, t2 = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double e = std::abs(tr.length[i] - ref.length[i]) / L;
    s2 += e * e, mx = std::max(mx, e);
    t2 += (tr.tip[i] - ref.tip[i]).squaredNorm() / (L * L);
  }
  r.rms_length_error = std::sqrt(s2 / n), r.max_length_error = mx, r.rms_tip_error = std::sqrt(t2 / n);
}

// --- c. large deformation --------------------------------------------------------------------

struct DeformRow {
  BodyMethod method = BodyMethod::Full;
  std::string scenario, material;
  bool failed = false, recovered = false;
  double fail_time = kNaN, start_tip_x = kNaN, final_max_displacement = kNaN;
  int inverted_start = 0, inverted_end = -1;
  std::int64_t clamped = 0, steps = 0;
  std::string reason;
};

DeformRow run_deform(BeamSpec spec, const std::string& scenario, double T) {
  DeformRow r;
  r.method = spec.method, r.scenario = scenario, r.material = std::string(to_string(spec.model));
  auto world = build(spec);
  World& w = *world;
  const Mat3X X = w.positions(0);
  const double L = spec.size.x();
  Mat3X x = X, v = Mat3X::Zero(3, X.cols());
  if (scenario == "squash") {
    x.row(0) *= 0.2;  // every vertex to 20% of its distance from the clamp
  } else {
    v.row(0) = -40.0 * X.row(0) / L;  // 40 m/s at the tip, towards the clamp
  }
  if (!w.set_state(0, Eigen::Map<const VecX>(x.data(), x.size()), Eigen::Map<const VecX>(v.data(), v.size())))
    throw SetupError{spec.tag + ": set_state refused the " + scenario + " state"};
  r.start_tip_x = probe(w, 0).x();
  r.inverted_start = inverted_tets(w);
  const int n = static_cast<int>(std::lround(T / spec.dt));
  for (int s = 0; s < n; ++s) {
    const StepStatus st = w.step();
    if (st.failed()) {
      r.failed = true, r.fail_time = (s + 1) * spec.dt, r.reason = st.message;
      break;
    }
    const double far = (w.positions(0) - X).colwise().norm().maxCoeff();
    if (!std::isfinite(far) || far > 10.0 * L) {
      r.failed = true, r.fail_time = (s + 1) * spec.dt;
      r.reason = "a vertex left the 10 L box (no step failure reported)";
      break;
    }
  }
  r.clamped = w.stats().clamped_steps, r.steps = w.stats().steps;
  const Mat3X xe = w.positions(0);
  r.final_max_displacement = (xe - X).colwise().norm().maxCoeff() / L;
  r.inverted_end = inverted_tets(w);
  r.recovered = !r.failed && r.inverted_end == 0 && r.final_max_displacement < 0.1;
  return r;
}

// --- d. condition number ---------------------------------------------------------------------

struct CondSample {
  double E = 0;
  int step = 0;
  double time = 0, cond = kNaN, lmin = kNaN, lmax = kNaN, cond_rigid = kNaN, cond_deform = kNaN;
};

void extreme_eigenvalues(const MatX& A, double& lmin, double& lmax) {
  Eigen::SelfAdjointEigenSolver<MatX> es(A, Eigen::EigenvaluesOnly);
  if (es.info() != Eigen::Success || A.rows() == 0) {
    lmin = lmax = kNaN;
    return;
  }
  lmin = es.eigenvalues()(0), lmax = es.eigenvalues()(A.rows() - 1);
}

double cond_of(double lmin, double lmax) {
  return lmin > 0.0 ? lmax / lmin : std::numeric_limits<double>::infinity();
}

CondSample condition_now(World& w, double E, int step) {
  CondSample c{E, step, w.time()};
  const auto& sys = w.registry().get<UnifiedSystem>(w.entity(0));
  const auto& model = w.registry().get<SubspaceModel>(w.entity(0));
  const MatX A = 0.5 * (sys.A + sys.A.transpose());
  extreme_eigenvalues(A, c.lmin, c.lmax);
  c.cond = cond_of(c.lmin, c.lmax);
  std::vector<int> rigid, deform;
  for (std::size_t i = 0; i < model.size.size(); ++i) {
    for (int k = 0; k < model.modes[i]; ++k) deform.push_back(model.offset[i] + k);
    for (int k = model.modes[i]; k < model.size[i]; ++k) rigid.push_back(model.offset[i] + k);
  }
  auto block_cond = [&](const std::vector<int>& idx) {
    if (idx.empty()) return kNaN;
    MatX B(idx.size(), idx.size());
    for (std::size_t j = 0; j < idx.size(); ++j)
      for (std::size_t i = 0; i < idx.size(); ++i) B(i, j) = A(idx[i], idx[j]);
    double lo, hi;
    extreme_eigenvalues(B, lo, hi);
    return cond_of(lo, hi);
  };
  c.cond_rigid = block_cond(rigid), c.cond_deform = block_cond(deform);
  return c;
}

struct Summary {
  double min = kNaN, med = kNaN, max = kNaN;
};
Summary summarize(std::vector<double> v) {
  v.erase(std::remove_if(v.begin(), v.end(), [](double x) { return !std::isfinite(x); }), v.end());
  if (v.empty()) return {};
  return {*std::min_element(v.begin(), v.end()), median(v), *std::max_element(v.begin(), v.end())};
}

// --- the command -----------------------------------------------------------------------------

struct StabilityOpts {
  std::string out;
  bool quick = false;
};

int run_stability(const StabilityOpts& o) {
  const auto t_all = Clock::now();
  std::error_code ec;
  fs::create_directories(o.out, ec);
  if (ec || !fs::is_directory(o.out)) {
    std::fprintf(stderr, "error: bench stability: cannot create --out directory '%s': %s\n", o.out.c_str(),
                 ec ? ec.message().c_str() : "not a directory");
    return 2;
  }
  // Bakes (bases, spring splits) are cached per method and E in a private folder, so the
  // h columns of the grid reuse them; it is removed at the end.
  const fs::path bake_dir = fs::temp_directory_path() / ("quilt_bench_stability_" + std::to_string(::getpid()));
  struct Cleanup {
    fs::path p;
    ~Cleanup() {
      std::error_code e;
      fs::remove_all(p, e);
    }
  } cleanup{bake_dir};

  const std::array<int, 3> cells = o.quick ? std::array<int, 3>{10, 2, 2} : std::array<int, 3>{20, 4, 4};
  const std::vector<BodyMethod> methods = {BodyMethod::Full, BodyMethod::Subspace, BodyMethod::Multidomain,
                                           BodyMethod::TwoStep, BodyMethod::Springs};
  const std::vector<double> hs = o.quick ? std::vector<double>{1.0 / 30, 1.0 / 90, 1.0 / 360}
                                         : std::vector<double>{1.0 / 30, 1.0 / 60, 1.0 / 90, 1.0 / 180, 1.0 / 360};
  // 1e3 and 3e3 make the beam's gravity strain ρgL/E 10 and 3: the sag inverts elements and is
  // where the reduced methods' one Newton step and energy check first give way.
  const std::vector<double> Es = o.quick ? std::vector<double>{1e4, 1e6, 1e8}
                                         : std::vector<double>{1e3, 3e3, 1e4, 1e5, 1e6, 1e7, 1e8};
  const double T_map = o.quick ? 0.5 : 1.0;
  int status = 0;
  auto write = [&](const std::string& name, const std::string& text) {
    const std::string path = (fs::path(o.out) / name).string();
    auto st = write_file_atomic(path, text);
    if (!st.ok()) {
      std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
      status = 4;
    }
    return path;
  };
  auto png = [&](const std::string& name, int wdt, int hgt, const std::string& body) {
    const std::string path = (fs::path(o.out) / name).string();
    if (!draw_png(path, wdt, hgt, body)) {
      std::fprintf(stderr, "error: gnuplot could not draw %s (is gnuplot installed?)\n", path.c_str());
      status = 4;
    }
  };
  std::printf("quilt bench stability%s: beam 1 x 0.1 x 0.1 m, %d x %d x %d cells, StVK nu = 0.35, rho = 1000\n\n",
              o.quick ? " --quick" : "", cells[0], cells[1], cells[2]);

  // a. stability map
  auto t0 = Clock::now();
  std::vector<MapCell> map;
  for (BodyMethod m : methods)
    for (double E : Es)
      for (double h : hs) {
        BeamSpec s;
        s.method = m, s.cells = cells, s.youngs = E, s.dt = h, s.bake_dir = bake_dir.string();
        s.tag = method_name(m) + "_E" + fmt("%.0e", E);
        map.push_back(run_map_cell(s, T_map));
      }
  {
    std::ostringstream csv;
    csv.precision(10);
    csv << "method,h,E,stable,fail_time,max_tip_displacement,unconverged_steps,clamped_steps,steps,reason\n";
    for (const auto& c : map)
      csv << method_name(c.method) << ',' << c.h << ',' << c.E << ',' << (c.stable ? 1 : 0) << ','
          << (std::isnan(c.fail_time) ? std::string("") : fmt("%.6g", c.fail_time)) << ',' << c.max_tip << ','
          << c.unconverged << ',' << c.clamped << ',' << c.steps << ',' << csv_safe(c.reason, "-") << '\n';
    write("stability_map.csv", csv.str());
    std::ostringstream gp;
    gp << "set multiplot layout 1," << methods.size() << " title 'stability map: " << cells[0] << "x" << cells[1]
       << "x" << cells[2] << " clamped beam under gravity, " << T_map
       << " s per cell (green stable, orange stable with unconverged Newton steps, red unstable)'\n"
       << "set xlabel 'h [s]'\nset ylabel 'log10 E [Pa]'\nunset key\n"
       << "set xrange [-0.6:" << hs.size() - 0.4 << "]\nset xtics (";
    for (std::size_t i = 0; i < hs.size(); ++i) gp << (i ? ", " : "") << "'1/" << fmt("%.0f", 1.0 / hs[i]) << "' " << i;
    gp << ")\nset yrange [" << std::log10(Es.front()) - 0.6 << ":" << std::log10(Es.back()) + 0.6 << "]\n";
    for (BodyMethod m : methods) {
      gp << "set title '" << method_name(m) << "'\n$d" << method_name(m) << " << EOD\n";
      for (const auto& c : map)
        if (c.method == m)
          gp << (std::find(hs.begin(), hs.end(), c.h) - hs.begin()) << ' ' << std::log10(c.E) << ' '
             << (c.stable ? (c.unconverged > 0 ? 0xfdae61 : 0x1a9850) : 0xd73027) << '\n';
      gp << "EOD\nplot $d" << method_name(m) << " using 1:2:3 with points pt 5 ps 3 lc rgb variable\n";
    }
    gp << "unset multiplot";
    png("stability_map.png", 1500, 420, gp.str());
  }
  std::printf("a. stability map (%g s per cell; 'ok' stable, else the first failing time in s; "
              "* = full space with unconverged Newton steps)\n",
              T_map);
  for (BodyMethod m : methods) {
    std::printf("  %-11s  E \\ h ", method_name(m).c_str());
    for (double h : hs) std::printf("   1/%-4.0f", 1.0 / h);
    std::printf("\n");
    for (double E : Es) {
      std::printf("  %11s %7.0e", "", E);
      for (double h : hs)
        for (const auto& c : map)
          if (c.method == m && c.h == h && c.E == E) {
            const std::string s = c.stable ? (c.unconverged > 0 ? "ok*" : "ok") : fmt("%.3f", c.fail_time);
            std::printf(" %9s", s.c_str());
          }
      std::printf("\n");
    }
  }
  {
    std::map<std::string, int> reasons;
    for (const auto& c : map)
      if (!c.stable) ++reasons[method_name(c.method) + ": " + c.reason.substr(0, 90)];
    if (!reasons.empty()) std::printf("  failures:\n");
    for (const auto& [k, n] : reasons) std::printf("    %2d x %s\n", n, k.c_str());
  }
  std::printf("  (%.1f s)\n\n", seconds_since(t0));
  std::fflush(stdout);

  // b. spinning bar
  t0 = Clock::now();
  const std::vector<double> omegas = o.quick ? std::vector<double>{5, 20, 40} : std::vector<double>{2, 5, 10, 20, 40};
  const double h_spin = 1.0 / 60.0, E_spin = 1e6;
  const int spin_steps = o.quick ? 30 : 60, ref_sub = 16;
  std::vector<SpinRow> spin;
  for (double w : omegas) {
    BeamSpec base;
    base.cells = cells, base.youngs = E_spin, base.dt = h_spin, base.gravity = Vec3::Zero(), base.clamped = false;
    base.angular_velocity = Vec3(0.0, 0.0, w), base.bake_dir = bake_dir.string();
    BeamSpec ref = base;
    ref.method = BodyMethod::Full, ref.dt = h_spin / ref_sub, ref.tag = "spin_ref";
    Trace tref;
    auto wref = build(ref);
    SpinRow rref = run_spin(*wref, "full h/16 (reference)", w, spin_steps, ref_sub, h_spin, tref);
    compare_spin(rref, tref, tref, base.size.x());
    spin.push_back(rref);
    // Each variant takes one step of h (max_turn = 0), so the rows compare the schemes; the
    // default row takes the substeps a fast spin gets by default, and the row after it shows
    // the default scheme in one step.
    struct Variant {
      std::string name;
      BodyMethod method;
      int newton;
      InertiaModel inertia;
      TangentModel tangent;
      AngularMomentum momentum;
      double max_turn = 0.0;
    };
    const auto P = InertiaModel::Paper;
    const auto Sym = TangentModel::Symmetric, Full = TangentModel::Full;
    const auto Solver = AngularMomentum::Solver, Keep = AngularMomentum::Conserve;
    const std::vector<Variant> variants = {
        {"full h", BodyMethod::Full, 0, P, Sym, Solver},
        {"multidomain 1 Newton (paper)", BodyMethod::Multidomain, 1, P, Sym, Solver},
        {"multidomain 3 Newton (paper)", BodyMethod::Multidomain, 3, P, Sym, Solver},
        {"multidomain exact inertia (paper)", BodyMethod::Multidomain, 1, InertiaModel::Exact, Sym, Solver},
        {"multidomain full tangent", BodyMethod::Multidomain, 1, P, Full, Solver},
        {"multidomain full tangent 3 Newton", BodyMethod::Multidomain, 3, P, Full, Solver},
        {"multidomain default (full tangent + |L| kept; substeps)", BodyMethod::Multidomain, 1, P, Full, Keep,
         WorldSettings{}.max_turn},
        {"multidomain default in one step (max_turn = 0)", BodyMethod::Multidomain, 1, P, Full, Keep}};
    for (const auto& v : variants) {
      BeamSpec s = base;
      s.method = v.method, s.newton_iterations = v.newton, s.inertia = v.inertia, s.tag = "spin_" + method_name(v.method);
      s.tangent = v.tangent, s.momentum = v.momentum, s.max_turn = v.max_turn;
      auto world = build(s);
      Trace tr;
      SpinRow r = run_spin(*world, v.name, w, spin_steps, 1, h_spin, tr);
      compare_spin(r, tr, tref, base.size.x());
      spin.push_back(r);
    }
  }
  std::vector<std::string> spin_variants;
  for (const auto& r : spin)
    if (std::find(spin_variants.begin(), spin_variants.end(), r.variant) == spin_variants.end())
      spin_variants.push_back(r.variant);
  {
    std::ostringstream csv;
    csv.precision(10);
    csv << "variant,omega,failed,fail_time,rms_length_error,max_length_error,rms_tip_error,final_length,L_ratio,reason\n";
    for (const auto& r : spin)
      csv << csv_safe(r.variant) << ',' << r.omega << ',' << (r.failed ? 1 : 0) << ','
          << (std::isnan(r.fail_time) ? std::string("") : fmt("%.6g", r.fail_time)) << ',' << r.rms_length_error << ','
          << r.max_length_error << ',' << r.rms_tip_error << ',' << r.final_length << ',' << r.L_ratio << ','
          << csv_safe(r.reason, "-") << '\n';
    write("spin.csv", csv.str());
    std::ostringstream gp;
    gp << "set multiplot layout 1,2 title 'free two-domain bar spun about z, E = 1e6, h = 1/60, " << spin_steps * h_spin
       << " s; reference full space at h/16 (failed runs: error up to the failure)'\n"
       << "set logscale xy\nset grid\nset key top left font ',9'\nset xlabel 'omega [rad/s]'\n";
    for (int panel = 0; panel < 2; ++panel) {
      gp << (panel == 0 ? "set ylabel 'RMS bar length error / L'\nset title 'length'\n"
                        : "set ylabel 'RMS tip position error / L'\nset title 'tip'\n");
      std::string plot = "plot ";
      for (std::size_t i = 0; i < spin_variants.size(); ++i) {
        if (spin_variants[i].find("reference") != std::string::npos) continue;
        gp << "$s" << panel << "_" << i << " << EOD\n";
        for (const auto& r : spin)
          if (r.variant == spin_variants[i]) {
            const double e = panel == 0 ? r.rms_length_error : r.rms_tip_error;
            if (std::isfinite(e) && e > 0) gp << r.omega << ' ' << e << '\n';
          }
        gp << "EOD\n";
        double first_fail = kNaN;
        for (const auto& r : spin)
          if (r.variant == spin_variants[i] && r.failed && std::isnan(first_fail)) first_fail = r.omega;
        const std::string title =
            spin_variants[i] + (std::isnan(first_fail) ? "" : " (fails from omega = " + fmt("%g", first_fail) + ")");
        plot += std::string(plot.size() > 5 ? ", " : "") + "$s" + std::to_string(panel) + "_" + std::to_string(i) +
                " using 1:2 with linespoints lw 2 title '" + title + "'";
      }
      gp << plot << '\n';
    }
    gp << "unset multiplot";
    png("spin.png", 1300, 480, gp.str());
  }
  std::printf("b. spinning free bar (E = 1e6, h = 1/60, %.1f s; errors against full space at h/16, / L)\n", spin_steps * h_spin);
  std::printf("  %-30s %6s %8s %12s %12s %12s %8s\n", "variant", "omega", "failed", "rms len err", "max len err",
              "rms tip err", "|L|/|L0|");
  for (const auto& r : spin)
    std::printf("  %-30s %6.0f %8s %12.3e %12.3e %12.3e %8.4f\n", r.variant.c_str(), r.omega,
                r.failed ? fmt("%.3f s", r.fail_time).c_str() : "no", r.rms_length_error, r.max_length_error,
                r.rms_tip_error, r.L_ratio);
  {
    std::map<std::string, int> reasons;
    for (const auto& r : spin)
      if (r.failed) ++reasons[r.variant + ": " + r.reason.substr(0, 100)];
    if (!reasons.empty()) std::printf("  failures:\n");
    for (const auto& [k, n] : reasons) std::printf("    %2d x %s\n", n, k.c_str());
  }
  std::printf("  (%.1f s)\n\n", seconds_since(t0));
  std::fflush(stdout);

  // c. large deformation
  t0 = Clock::now();
  const double T_def = o.quick ? 1.0 : 2.0;
  std::vector<DeformRow> deform;
  for (MaterialModel mat : {MaterialModel::StVK, MaterialModel::NeoHookean})
    for (const char* scenario : {"squash", "impact"})
      for (BodyMethod m : methods) {
        BeamSpec s;
        s.method = m, s.cells = cells, s.youngs = 1e6, s.model = mat, s.dt = 1.0 / 60, s.gravity = Vec3::Zero();
        s.bake_dir = bake_dir.string();
        s.tag = "deform_" + method_name(m) + "_" + std::string(to_string(mat));
        deform.push_back(run_deform(s, scenario, T_def));
      }
  {
    std::ostringstream csv;
    csv.precision(10);
    csv << "method,scenario,material,failed,fail_time,recovered,start_tip_x,final_max_displacement,inverted_start,"
           "inverted_end,clamped_steps,steps,reason\n";
    for (const auto& r : deform)
      csv << method_name(r.method) << ',' << r.scenario << ',' << r.material << ',' << (r.failed ? 1 : 0) << ','
          << (std::isnan(r.fail_time) ? std::string("") : fmt("%.6g", r.fail_time)) << ',' << (r.recovered ? 1 : 0)
          << ',' << r.start_tip_x << ',' << r.final_max_displacement << ',' << r.inverted_start << ','
          << r.inverted_end << ',' << r.clamped << ',' << r.steps << ',' << csv_safe(r.reason, "-") << '\n';
    write("large_deformation.csv", csv.str());
  }
  std::printf("c. large deformation (E = 1e6, no gravity, h = 1/60, %g s): squash = start at 20%% length, impact = "
              "40 m/s ramp towards the clamp\n",
              T_def);
  std::printf("  %-11s %-10s %-7s %9s %9s %8s %10s %9s %9s %8s\n", "method", "material", "case", "failed", "recovered",
              "tip x0", "end disp/L", "inv start", "inv end", "clamped");
  for (const auto& r : deform)
    std::printf("  %-11s %-10s %-7s %9s %9s %8.3f %10.3e %9d %9d %4lld/%lld\n", method_name(r.method).c_str(),
                r.material.c_str(), r.scenario.c_str(), r.failed ? fmt("%.3f s", r.fail_time).c_str() : "no",
                r.recovered ? "yes" : "no", r.start_tip_x, r.final_max_displacement, r.inverted_start, r.inverted_end,
                static_cast<long long>(r.clamped), static_cast<long long>(r.steps));
  {
    std::map<std::string, int> reasons;
    for (const auto& r : deform)
      if (r.failed) ++reasons[method_name(r.method) + ": " + r.reason.substr(0, 100)];
    if (!reasons.empty()) std::printf("  failures:\n");
    for (const auto& [k, n] : reasons) std::printf("    %2d x %s\n", n, k.c_str());
  }
  std::printf("  (%.1f s)\n\n", seconds_since(t0));
  std::fflush(stdout);

  // d. condition number of A
  t0 = Clock::now();
  const std::vector<double> cond_Es = o.quick ? std::vector<double>{1e7} : std::vector<double>{1e5, 1e6, 1e7, 1e8};
  const double h_cond = 1.0 / 90.0;
  const int cond_steps = o.quick ? 45 : 180, every = o.quick ? 5 : 3;
  std::vector<CondSample> cond;
  for (double E : cond_Es) {
    BeamSpec s;
    s.method = BodyMethod::Multidomain, s.cells = cells, s.youngs = E, s.dt = h_cond, s.bake_dir = bake_dir.string();
    s.tag = "cond_E" + fmt("%.0e", E);
    auto world = build(s);
    for (int k = 1; k <= cond_steps; ++k) {
      if (world->step().failed()) break;
      if (k % every == 0 || k == 1) cond.push_back(condition_now(*world, E, k));
    }
  }
  {
    std::ostringstream csv;
    csv.precision(10);
    csv << "E,step,time,cond_A,lambda_min,lambda_max,cond_rigid_block,cond_deformation_block\n";
    for (const auto& c : cond)
      csv << c.E << ',' << c.step << ',' << c.time << ',' << c.cond << ',' << c.lmin << ',' << c.lmax << ','
          << c.cond_rigid << ',' << c.cond_deform << '\n';
    write("condition.csv", csv.str());
    std::ostringstream gp;
    gp << "set logscale y\nset grid\nset key outside right font ',9'\nset xlabel 'time [s]'\n"
       << "set ylabel '2-norm condition number'\nset format y '10^{%L}'\n"
       << "set title 'cond(A), multidomain beam " << cells[0] << "x" << cells[1] << "x" << cells[2]
       << ", h = 1/90 (solid: A; dashed: its decoupled rigid/deformation blocks)\\npaper, octopus with 17 domains: "
          "A 1e8-1e9, two-step 1e3-1e4'\n";
    std::string plot = "plot ";
    for (std::size_t i = 0; i < cond_Es.size(); ++i) {
      gp << "$c" << i << " << EOD\n";
      for (const auto& c : cond)
        if (c.E == cond_Es[i])
          gp << c.time << ' ' << c.cond << ' ' << std::max(c.cond_rigid, c.cond_deform) << '\n';
      gp << "EOD\n";
      plot += std::string(i ? ", " : "") + "$c" + std::to_string(i) + " using 1:2 with lines lw 2 lt " +
              std::to_string(i + 1) + " title 'A, E = " + fmt("%.0e", cond_Es[i]) + "', $c" + std::to_string(i) +
              " using 1:3 with lines dt 2 lt " + std::to_string(i + 1) + " title 'decoupled, E = " +
              fmt("%.0e", cond_Es[i]) + "'";
    }
    gp << plot;
    png("condition.png", 1100, 480, gp.str());
  }
  std::printf("d. condition number of the unified matrix A (multidomain beam, gravity, h = 1/90, %.1f s, every %d steps)\n",
              cond_steps * h_cond, every);
  std::printf("  %8s %10s %10s %10s   %-31s\n", "E", "min", "median", "max", "decoupled blocks (two-step): min/median/max");
  for (double E : cond_Es) {
    std::vector<double> a, d;
    for (const auto& c : cond)
      if (c.E == E) a.push_back(c.cond), d.push_back(std::max(c.cond_rigid, c.cond_deform));
    const Summary sa = summarize(a), sd = summarize(d);
    std::printf("  %8.0e %10.3e %10.3e %10.3e   %.3e / %.3e / %.3e\n", E, sa.min, sa.med, sa.max, sd.min, sd.med, sd.max);
  }
  std::printf("  paper (octopus, 17 domains): A up to 1e8-1e9; the two-step scheme's decoupled matrix 1e3-1e4\n");
  std::printf("  (%.1f s)\n\n", seconds_since(t0));
  std::fflush(stdout);

  double load = -1;
  if (std::FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf", &load) != 1) load = -1;
    std::fclose(f);
  }
  std::printf("outputs in %s; total run time %.1f s (load average at the end: %.2f)\n", o.out.c_str(),
              seconds_since(t_all), load);
  return status;
}

}  // namespace

void add_bench_stability_command(CLI::App& bench, int& exit_code) {
  auto o = std::make_shared<StabilityOpts>();
  CLI::App* st = bench.add_subcommand(
      "stability", "where each method goes unstable: h x E map, spinning bar, large deformation, cond(A)");
  st->add_option("--out", o->out, "output directory (created): CSV and PNG files");
  st->add_flag("--quick", o->quick, "smaller beam, grid and runs (about 15 s)");
  st->allow_extras();  // unknown arguments are reported below with exit code 2
  st->callback([o, st, &exit_code] {
    if (!st->remaining().empty()) {
      std::fprintf(stderr, "error: bench stability: unknown argument '%s' (options: --out DIR [--quick])\n",
                   st->remaining().front().c_str());
      exit_code = 2;
      return;
    }
    if (o->out.empty()) {
      std::fprintf(stderr, "error: bench stability: --out DIR is required\n");
      exit_code = 2;
      return;
    }
    try {
      exit_code = run_stability(*o);
    } catch (const SetupError& e) {
      std::fprintf(stderr, "error: bench stability: could not build a world: %s\n", e.message.c_str());
      exit_code = 3;
    }
  });
}

}  // namespace quilt::cli
