// quilt bench scaling MESH... --out DIR [--domains K] [--modes R] [--steps N] [--reconstruct MODE]
// ms/step against mesh size at a fixed number of domains × modes, split by stage (issue 15):
// with cubature the physics should cost the same on every mesh (the rules have about as many
// elements whatever the mesh), and only the reconstruction of what is read (the render
// surface) grow with it. Each mesh is set up the same way: scaled to 1.5 m along its longest
// axis, that axis up, the bottom 5% pinned, StVK E = 1e7, ν = 0.35, ρ = 1000, METIS domains,
// domain + uniform interface cubature trained on the reduced model, pushed sideways at 0.3 m/s.
// Writes DIR/scaling.csv and DIR/scaling.png (gnuplot), bakes under DIR/bakes.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "commands/bench_configs.hpp"
#include "commands/bench_flops.hpp"
#include "commands/bench_output.hpp"
#include "commands/commands.hpp"
#include "commands/common.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/engine/schedule/scheduler.hpp"
#include "quilt/engine/util/profile.hpp"

namespace quilt::cli {

namespace {

struct ScalingRow {
  std::string mesh;
  int vertices = 0, tets = 0, dofs = 0;
  long domain_samples = 0, coupling_samples = 0;
  int reconstructed = 0;
  double build_s = 0, median_ms = 0;  ///< World::create: the bake, or loading it from DIR/bakes
  std::map<std::string, double> stage_ms;
};

// The body every mesh gets (see the file comment); bakes keyed by content land in `bake_dir`.
SceneDesc scaling_scene(const std::string& path, const TetMesh& mesh, int domains, int modes, ReconstructMode reconstruct,
                        const std::string& bake_dir) {
  const Mat3X& X = mesh.rest_positions;
  const Vec3 lo = X.rowwise().minCoeff(), hi = X.rowwise().maxCoeff();
  int up = 0;
  (hi - lo).maxCoeff(&up);
  const double height = 1.5, s = height / (hi - lo)[up];
  SceneDesc scene;
  scene.path = (std::filesystem::path(bake_dir) / "scaling.toml").string();
  scene.bake_dir = bake_dir;
  scene.settings.dt = 1.0 / 60.0;
  scene.settings.gravity = Vec3::Zero();
  scene.settings.gravity[up] = -9.81;
  scene.settings.reconstruct = reconstruct;
  BodyDesc b;
  b.name = "body";
  b.mesh.path = path;
  b.method = BodyMethod::Multidomain;
  b.material.model = MaterialModel::StVK;
  b.material.youngs_modulus = 1e7;
  b.material.poisson_ratio = 0.35;
  b.material.density = 1000.0;
  b.initial.scale = s;
  b.initial.translation = -s * lo;
  b.initial.velocity[(up + 1) % 3] = 0.3;
  b.has_domains = true;
  b.partition.method = PartitionMethod::Metis;
  b.partition.count = domains;
  b.partition.seed = 1;
  b.basis.modes = modes;
  b.cubature.domain = DomainCubature::Optimized;
  b.cubature.interface = InterfaceCubature::Uniform;
  PinDesc pin{Vec3::Constant(-1.0), Vec3::Constant(height + 1.0)};
  pin.box_max[up] = 0.05 * height;
  b.pins.push_back(pin);
  scene.bodies.push_back(b);
  return scene;
}

void write_chart(const std::string& png, const std::vector<ScalingRow>& rows, const std::vector<std::string>& stages,
                 int domains, int modes) {
  // Stages that never cost a hundredth of a millisecond (contact, full space in a scene
  // without them) only crowd the key.
  std::vector<std::string> shown;
  for (const auto& st : stages)
    for (const auto& r : rows)
      if (r.stage_ms.count(st) && r.stage_ms.at(st) >= 0.01) {
        shown.push_back(st);
        break;
      }
  std::ostringstream data;
  for (const auto& r : rows) {
    data << r.tets << ' ' << r.median_ms;
    for (const auto& st : shown) data << ' ' << (r.stage_ms.count(st) ? r.stage_ms.at(st) : 0.0);
    data << '\n';
  }
  std::ostringstream gp;
  gp << "$d << EOD\n" << data.str() << "EOD\n";
  gp << "set title 'ms/step against mesh size: " << domains << " domains x " << modes
     << " modes, domain + interface cubature'\n";
  gp << "set xlabel 'tets'\nset ylabel 'ms/step (median)'\nset logscale x\nset key outside right top\nset grid\n";
  gp << "set yrange [0:*]\nset offsets graph 0.05, graph 0.05, 0, 0\n";
  gp << "plot $d using 1:2 with linespoints lw 3 title 'step'";
  for (std::size_t k = 0; k < shown.size(); ++k)
    gp << ", $d using 1:" << k + 3 << " with linespoints title '" << shown[k] << "'";
  gp << '\n';
  if (!draw_png(png, 900, 560, gp.str())) std::fprintf(stderr, "warning: %s: gnuplot could not draw the chart\n", png.c_str());
}

}  // namespace

void add_bench_scaling_command(CLI::App& bench, int& exit_code) {
  struct Opts {
    std::vector<std::string> meshes;
    std::string out, reconstruct = "surface";
    int domains = 11, modes = 20, steps = 60;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* c = bench.add_subcommand("scaling", "ms/step against mesh size at fixed domains x modes, by stage");
  c->add_option("meshes", o->meshes, "tet mesh files (.msh .node/.ele .veg), any order")->required();
  c->add_option("--out", o->out, "output folder: scaling.csv, scaling.png, bakes/")->required();
  c->add_option("--domains", o->domains, "METIS domains (default 11)")->check(CLI::Range(1, 256));
  c->add_option("--modes", o->modes, "modes per domain (default 20)")->check(CLI::Range(1, 200));
  c->add_option("--steps", o->steps, "timed steps after one warm-up step (default 60)")->check(CLI::Range(1, 100000));
  c->add_option("--reconstruct", o->reconstruct, "surface (default), probes or all")
      ->check(CLI::IsMember({"surface", "probes", "all"}));
  c->callback([o, &exit_code] {
    if (!create_folder(o->out)) {
      exit_code = 4;
      return;
    }
    const std::string bake_dir = (std::filesystem::path(o->out) / "bakes").string();
    if (!create_folder(bake_dir)) {
      exit_code = 4;
      return;
    }
    const ReconstructMode mode = o->reconstruct == "all"      ? ReconstructMode::All
                                 : o->reconstruct == "probes" ? ReconstructMode::Probes
                                                              : ReconstructMode::Surface;
    std::vector<ScalingRow> rows;
    std::vector<std::string> stages;
    for (const auto& path : o->meshes) {
      Warnings w;
      auto mesh = load_tet_mesh(path, w);
      if (!mesh.ok()) {
        std::fprintf(stderr, "error: %s\n", mesh.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      ScalingRow row;
      row.mesh = path;
      row.vertices = mesh->vertex_count();
      row.tets = mesh->tet_count();
      const auto t0 = std::chrono::steady_clock::now();
      auto made = World::create(scaling_scene(path, *mesh, o->domains, o->modes, mode, bake_dir), w);
      row.build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (!made.ok()) {
        std::fprintf(stderr, "error: %s\n", made.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      World& world = *made.value();
      const std::vector<double> ms = timed_steps(world, o->steps, path);
      if (ms.empty()) {
        exit_code = 3;
        return;
      }
      row.median_ms = median(ms);
      row.dofs = degrees_of_freedom(world, world.body_ids().front());
      for (const auto& [stage, t] : world.scheduler().stage_medians()) {
        row.stage_ms[stage] = t;
        if (std::find(stages.begin(), stages.end(), stage) == stages.end()) stages.push_back(stage);
      }
      const auto work = world_stage_work(world);
      if (work.count("domain dynamics")) row.domain_samples = work.at("domain dynamics").elements;
      if (work.count("coupling")) row.coupling_samples = work.at("coupling").elements;
      if (const auto* m = world.registry().try_get<SubspaceModel>(world.entity(world.body_ids().front())))
        row.reconstructed = m->reconstruct == ReconstructMode::All ? m->assembly->vertex_count
                                                                   : static_cast<int>(m->read_vertices.size());
      std::fprintf(stderr, "%s: %d tets, built in %.1f s, %.3f ms/step\n", path.c_str(), row.tets, row.build_s, row.median_ms);
      rows.push_back(std::move(row));
    }
    std::sort(rows.begin(), rows.end(), [](const ScalingRow& a, const ScalingRow& b) { return a.tets < b.tets; });
    std::ostringstream csv;
    csv << "mesh,vertices,tets,domains,modes,dofs,domain_samples,coupling_samples,reconstructed_vertices,build_s,steps,median_ms";
    for (std::string st : stages) {
      std::replace(st.begin(), st.end(), ' ', '_');  // "domain dynamics" → domain_dynamics_ms
      csv << ',' << csv_safe(st) << "_ms";
    }
    csv << '\n';
    std::printf("%-44s %8s %8s %6s %8s %8s %8s %8s %9s", "mesh", "verts", "tets", "dofs", "dom.smp", "cpl.smp", "recon.v",
                "build s", "ms/step");
    for (const auto& st : stages) std::printf(" %14.14s", st.c_str());
    std::printf("\n");
    for (const auto& r : rows) {
      csv << csv_safe(r.mesh) << ',' << r.vertices << ',' << r.tets << ',' << o->domains << ',' << o->modes << ','
          << r.dofs << ',' << r.domain_samples << ',' << r.coupling_samples << ',' << r.reconstructed << ',' << r.build_s
          << ',' << o->steps << ',' << r.median_ms;
      std::printf("%-44s %8d %8d %6d %8ld %8ld %8d %8.1f %9.3f", r.mesh.c_str(), r.vertices, r.tets, r.dofs,
                  r.domain_samples, r.coupling_samples, r.reconstructed, r.build_s, r.median_ms);
      for (const auto& st : stages) {
        const double t = r.stage_ms.count(st) ? r.stage_ms.at(st) : 0.0;
        csv << ',' << t;
        std::printf(" %14.3f", t);
      }
      csv << '\n';
      std::printf("\n");
    }
    const std::string csv_path = (std::filesystem::path(o->out) / "scaling.csv").string();
    if (auto st = write_file_atomic(csv_path, csv.str()); !st.ok()) {
      std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
      exit_code = 4;
      return;
    }
    write_chart((std::filesystem::path(o->out) / "scaling.png").string(), rows, stages, o->domains, o->modes);
    std::printf("wrote %s and scaling.png\n", csv_path.c_str());
  });
}

}  // namespace quilt::cli
