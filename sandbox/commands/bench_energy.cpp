// quilt bench energy --out DIR [--time T] [--quick] [--rates R...]
// The paper's Fig. 3: how the total energy of an undamped two-domain beam dissipates after an
// initial deformation, for the two-step scheme and the one-step (multidomain) scheme at several
// time steps. The beam is the paper's (1 × 0.1 × 0.1 m, 20 × 4 × 4 cells, StVK E = 1e7, ν = 0.35,
// ρ = 1000, clamped at x = 0, cut at x = 0.5, 20 interface-aware modes, exact forces, no damping).
// It starts at rest in its static equilibrium under gravity (engine/fem/static_solve, tip
// 0.15 m down), and is released with gravity off, so the exact motion keeps its energy forever
// and every loss is the integrator's. Energy = ½ vᵀMv + Ψ(x) of the reconstructed full-space
// vertices (lumped M, the body's own elastic energy), divided by its value at the start of the
// run (each method starts from its own projection of the bent shape). Full space (backward
// Euler, Newton to tolerance) is drawn for comparison: it dissipates too.
// h = 1/30, 1/60, 1/120, 1/240 s (--quick: 1/30, 1/120 and 2 s; --rates: h = 1/R each), T = 5 s unless --time.
// DIR/energy.csv: method,h,time,energy_J,relative (every step); DIR/energy_summary.csv: per run
// E(T)/E(0), the time at which it first fell below one half, the tip's amplitude over the last
// second, ms/step; DIR/energy.png: energy and tip displacement curves.
// Run time on 2 shared cores: about 1.5 minutes (full space at 1/240 s is most of it); --quick
// 15 s. Exit codes: 0 ok, 2 bad options, 3 setup failed, 4 an output could not be written.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "commands/bench_configs.hpp"
#include "commands/bench_output.hpp"
#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/analysis.hpp"

namespace quilt::cli {

namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
const double kNaN = std::numeric_limits<double>::quiet_NaN();

SceneDesc energy_beam(BodyMethod method, double h, bool gravity, const std::string& bake_dir) {
  SceneDesc scene;
  scene.path = (fs::path(bake_dir) / "energy_beam.toml").string();
  scene.bake_dir = bake_dir;
  scene.settings.dt = h;
  scene.settings.gravity = gravity ? Vec3(0.0, 0.0, -9.81) : Vec3::Zero();
  scene.settings.reconstruct = ReconstructMode::Probes;  // positions() rebuilds every vertex on demand
  // Energy is what is measured here; the one-step growth check stays on (default) as in use.
  BodyDesc b;
  b.name = "beam";
  b.mesh.generated_box = true;
  b.mesh.box_size = Vec3(1.0, 0.1, 0.1);
  b.mesh.box_cells = {20, 4, 4};
  b.method = method;
  b.material.model = MaterialModel::StVK;
  b.material.youngs_modulus = 1e7;
  b.material.poisson_ratio = 0.35;
  b.material.density = 1000.0;
  if (method != BodyMethod::Full) {
    b.has_domains = true;
    b.partition.method = PartitionMethod::Planes;
    b.partition.planes.push_back(Eigen::Vector4d(1.0, 0.0, 0.0, 0.5));
  }
  b.basis.modes = 20;
  b.pins.push_back({Vec3(-1e-6, -1.0, -1.0), Vec3(1e-6, 1.0, 1.0)});
  b.probes.push_back({"tip", Vec3(1.0, 0.05, 0.05)});
  scene.bodies.push_back(b);
  return scene;
}

double total_energy(World& w) {
  const FemModel& fem = w.registry().get<FemModel>(w.entity(0));
  const Mat3X x = w.positions(0), v = w.velocities(0);
  const double kinetic = 0.5 * (v.colwise().squaredNorm().transpose().cwiseProduct(fem.vertex_mass)).sum();
  return kinetic + compute_elastic_energy(*fem.assembly, Eigen::Map<const VecX>(x.data(), x.size()));
}

struct EnergyRun {
  std::string method;
  double h = 0, e0 = 0, final_ratio = kNaN, half_time = kNaN, ms_per_step = kNaN;
  std::vector<double> time, energy, tip;  // tip: z displacement of the tip probe from rest, m
  double tip_amplitude = kNaN;            // half the tip's z range over the last second, m
  std::string note;
};

std::string h_label(double h) { return "1/" + std::to_string(static_cast<int>(std::lround(1.0 / h))); }

}  // namespace

void add_bench_energy_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::string out;
    double time = 5.0;
    bool quick = false;
    std::vector<double> rates;  // steps per second; empty: the paper's 30, 60, 120, 240
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("energy", "energy dissipation of the undamped two-domain beam, one-step vs two-step (paper Fig. 3)");
  c->add_option("--out", o->out, "output folder (created)")->required();
  c->add_option("--time", o->time, "simulated seconds per run (default 5)")->check(CLI::Range(1e-6, 1e6));
  c->add_flag("--quick", o->quick, "h = 1/30 and 1/120, 2 s");
  c->add_option("--rates", o->rates, "steps per second to run (h = 1/rate), e.g. --rates 30 2000; full space runs at the first and last");
  c->callback([o, &exit_code] {
    if (o->quick) o->time = std::min(o->time, 2.0);
    if (!(o->time > 0)) {
      std::fprintf(stderr, "error: --time must be positive\n");
      exit_code = 2;
      return;
    }
    for (double r : o->rates)
      if (!(r > 0) || !std::isfinite(r)) {  // exit 2 with one line, as the other bad options here
        std::fprintf(stderr, "error: --rates: %g is not a positive number of steps per second\n", r);
        exit_code = 2;
        return;
      }
    const fs::path out(o->out);
    const std::string bake_dir = (out / "bakes").string();
    if (!create_folder(bake_dir)) {
      exit_code = 4;
      return;
    }
    auto make = [&](BodyMethod m, double h, bool gravity) -> std::unique_ptr<World> {
      Warnings w;
      auto r = World::create(energy_beam(m, h, gravity, bake_dir), w);
      if (!r.ok()) {
        std::fprintf(stderr, "error: %s\n", r.error().to_string().c_str());
        return nullptr;
      }
      return std::move(r.value());
    };
    // The bent start: static equilibrium under gravity, in full space.
    auto bent = make(BodyMethod::Full, 1.0 / 60.0, true);
    if (!bent) {
      exit_code = 3;
      return;
    }
    StaticSettings ss;
    ss.load_steps = 4;
    if (auto st = solve_static_equilibrium(*bent, ss); !st.ok()) {
      std::fprintf(stderr, "error: static start: %s\n", st.error().to_string().c_str());
      exit_code = 3;
      return;
    }
    const Mat3X x0 = bent->positions(0);
    const VecX x0v = Eigen::Map<const VecX>(x0.data(), x0.size());
    const VecX v0 = VecX::Zero(x0v.size());
    const double tip_drop = -(bent->probe_samples()[0].position.z() - 0.05);
    bent.reset();

    std::vector<double> hs = o->quick ? std::vector<double>{1.0 / 30, 1.0 / 120}
                                      : std::vector<double>{1.0 / 30, 1.0 / 60, 1.0 / 120, 1.0 / 240};
    if (!o->rates.empty()) {
      hs.clear();
      for (double r : o->rates) hs.push_back(1.0 / r);
    }
    std::vector<std::pair<BodyMethod, double>> plan;
    for (double h : hs) plan.push_back({BodyMethod::Multidomain, h});
    for (double h : hs) plan.push_back({BodyMethod::TwoStep, h});
    plan.push_back({BodyMethod::Full, hs.front()});
    if (hs.size() > 1) plan.push_back({BodyMethod::Full, hs.back()});
    const auto t_all = Clock::now();
    std::vector<EnergyRun> runs;
    for (const auto& [method, h] : plan) {
      EnergyRun r;
      r.method = std::string(to_string(method)), r.h = h;
      auto w = make(method, h, false);
      if (!w) {
        exit_code = 3;
        return;
      }
      if (!w->set_state(0, x0v, v0)) {
        std::fprintf(stderr, "error: set_state refused the bent start\n");
        exit_code = 3;
        return;
      }
      r.e0 = total_energy(*w);
      r.time.push_back(0.0), r.energy.push_back(r.e0), r.tip.push_back(w->probe_samples()[0].position.z() - 0.05);
      const int steps = static_cast<int>(std::lround(o->time / h));
      double ms = 0;
      for (int s = 0; s < steps; ++s) {
        const auto t0 = Clock::now();
        const StepStatus st = w->step();
        ms += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        if (st.failed()) {
          r.note = "step " + std::to_string(s) + " failed: " + st.message;
          break;
        }
        const double e = total_energy(*w);
        r.time.push_back((s + 1) * h), r.energy.push_back(e), r.tip.push_back(w->probe_samples()[0].position.z() - 0.05);
        if (std::isnan(r.half_time) && e < 0.5 * r.e0) r.half_time = (s + 1) * h;
      }
      r.ms_per_step = ms / std::max<std::size_t>(1, r.time.size() - 1);
      r.final_ratio = r.energy.back() / r.e0;
      {
        double lo = 1e300, hi = -1e300;
        for (std::size_t k = 0; k < r.time.size(); ++k)
          if (r.time[k] >= r.time.back() - 1.0 - 1e-9) lo = std::min(lo, r.tip[k]), hi = std::max(hi, r.tip[k]);
        r.tip_amplitude = 0.5 * (hi - lo);
      }
      std::fprintf(stderr, "%-12s h=%-6s E0 %.4f J  E(T)/E0 %.4f  half at %s s  tip amplitude (last 1 s) %.4f m  %.3f ms/step%s%s\n", r.method.c_str(),
                   h_label(h).c_str(), r.e0, r.final_ratio,
                   std::isnan(r.half_time) ? "never" : std::to_string(r.half_time).c_str(), r.tip_amplitude, r.ms_per_step,
                   r.note.empty() ? "" : "  ", r.note.c_str());
      runs.push_back(std::move(r));
    }

    std::ostringstream csv, sum;
    csv.precision(10), sum.precision(8);
    csv << "method,h,time,energy_J,relative,tip_z_m\n";
    sum << "method,h,steps,start_energy_J,final_over_start,half_time_s,tip_amplitude_last_s_m,ms_per_step,note\n";
    for (const EnergyRun& r : runs) {
      for (std::size_t i = 0; i < r.time.size(); ++i)
        csv << r.method << ',' << r.h << ',' << r.time[i] << ',' << r.energy[i] << ',' << r.energy[i] / r.e0 << ',' << r.tip[i] << '\n';
      sum << r.method << ',' << r.h << ',' << r.time.size() - 1 << ',' << r.e0 << ',' << r.final_ratio << ','
          << r.half_time << ',' << r.tip_amplitude << ',' << r.ms_per_step << ',' << csv_safe(r.note) << '\n';
    }
    for (const auto& [file, text] : {std::pair<std::string, std::string>{"energy.csv", csv.str()},
                                     {"energy_summary.csv", sum.str()}}) {
      if (auto st = write_file_atomic((out / file).string(), text); !st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
    // Two panels: the energy (Fig. 3) and the tip's vertical displacement, which tells a body
    // that keeps its energy by oscillating from one that keeps it as frozen strain.
    std::ostringstream gp, data;
    std::string energy_plot = "plot ", tip_plot = "plot ";
    for (std::size_t i = 0; i < runs.size(); ++i) {
      const EnergyRun& r = runs[i];
      data << "$r" << i << " << EOD\n";
      const std::size_t stride = std::max<std::size_t>(1, r.time.size() / 2000);
      for (std::size_t k = 0; k < r.time.size(); k += stride)
        data << r.time[k] << ' ' << r.energy[k] / r.e0 << ' ' << r.tip[k] << '\n';
      data << "EOD\n";
      int colour = 1;
      for (std::size_t k = 0; k < hs.size(); ++k)
        if (std::abs(hs[k] - r.h) < 1e-12) colour = static_cast<int>(k) + 1;
      const int dash = r.method == "multidomain" ? 1 : r.method == "twostep" ? 2 : 3;
      const std::string title = (r.method == "multidomain" ? std::string("one-step") : r.method) + ", h = " + h_label(r.h);
      const std::string style = " with lines lw 2 dt " + std::to_string(dash) + " lc " + std::to_string(colour);
      energy_plot += std::string(i ? ", " : "") + "$r" + std::to_string(i) + " using 1:2" + style + " title '" + title + "'";
      tip_plot += std::string(i ? ", " : "") + "$r" + std::to_string(i) + " using 1:3" + style + " notitle";
    }
    gp << data.str() << "set multiplot layout 2,1\nset grid\nset xlabel 'time (s)'\n"
       << "set key outside right top font ',9'\nset lmargin 12\nset rmargin 30\n"
       << "set title 'undamped two-domain beam released from a " << static_cast<int>(std::lround(tip_drop * 100))
       << " cm bend: one-step (solid), two-step (dashed), full space (dotted)'\n"
       << "set ylabel 'total energy / start energy'\nset yrange [0:1.1]\n" << energy_plot << "\n"
       << "set title 'tip vertical displacement'\nset ylabel 'm'\nset autoscale y\nunset key\n" << tip_plot
       << "\nunset multiplot\n";
    if (!draw_png((out / "energy.png").string(), 1100, 800, gp.str())) {
      std::fprintf(stderr, "error: gnuplot could not draw %s (is gnuplot installed?)\n", (out / "energy.png").c_str());
      exit_code = 4;
    }
    std::printf("%s", sum.str().c_str());
    std::printf("\nstart: static sag, tip %.4f m down; %s/{energy.csv,energy_summary.csv,energy.png} written in %.0f s\n",
                tip_drop, o->out.c_str(), std::chrono::duration<double>(Clock::now() - t_all).count());
  });
}

}  // namespace quilt::cli
