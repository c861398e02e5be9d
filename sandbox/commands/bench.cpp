// quilt bench scene SCENE.toml [--set k=v]... [--steps N] [--csv FILE]
// quilt bench cubature SCENE.toml [--samples N...] [--held-out N] [--csv FILE] [--png FILE]
// quilt bench full MESH... [--steps N] [--solver cholmod|ldlt] [--csv FILE]
// Full-space ms/step on given meshes: the longest axis's lowest 5% of vertices pinned,
// gravity across it, E chosen so the gravity strain ρgL/E is 5% on any mesh scale.
#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstdio>
#include <sstream>

#include "commands/commands.hpp"
#include "commands/bench_flops.hpp"
#include "commands/common.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/unified_system.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/schedule/scheduler.hpp"
#include "quilt/engine/util/profile.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "systems/bake/cubature_bake.hpp"
#include "systems/step/unified_solve.hpp"

namespace quilt::cli {

namespace {

struct FullBenchRow {
  std::string mesh;
  int vertices = 0, tets = 0;
  double median_ms = 0, min_ms = 0, max_ms = 0;
  double mean_newton = 0;
  int max_newton = 0;
};

}  // namespace

void add_bench_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::vector<std::string> meshes;
    int steps = 12;
    std::string solver = "auto", csv;
    double dt = 1.0 / 60.0;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* bench = app.add_subcommand("bench", "benchmarks (write medians; no timing asserts)");
  bench->require_subcommand(1);
  struct SceneOpts {
    std::string scene, csv;
    std::vector<std::string> sets, cuts;
    int steps = 30;
  };
  auto so = std::make_shared<SceneOpts>();
  CLI::App* sc = bench->add_subcommand("scene", "ms/step of a scene with the Table 3 breakdown, and the reduced solvers compared");
  sc->add_option("scene", so->scene, "scene file (TOML)")->required();
  sc->add_option("--set", so->sets, "override a scene key (e.g. body.armadillo.mesh=PATH)");
  sc->add_option("--cut", so->cuts, "cut a body first (TIME:BODY:px,py,pz:nx,ny,nz[:radius], as quilt run --cut)");
  sc->add_option("--steps", so->steps, "timed steps after one warm-up step (default 30)")->check(CLI::Range(1, 1000000));
  sc->add_option("--csv", so->csv, "also write ms/step per stage as CSV");
  sc->callback([so, &exit_code] {
    auto world = load_world(so->scene, so->sets, so->cuts);
    if (!world) {
      exit_code = 2;
      return;
    }
    const std::vector<double> ms = timed_steps(*world, so->steps, so->scene);
    if (ms.empty()) {
      exit_code = 3;
      return;
    }
    std::printf("%s: %d timed steps, median %.3f ms/step (min %.3f, max %.3f)\n\n", so->scene.c_str(), so->steps,
                median(ms), *std::min_element(ms.begin(), ms.end()), *std::max_element(ms.begin(), ms.end()));
    std::printf("%s\n", world->timing_table().c_str());
    print_stage_rates(*world);
    for (int b = 0; b < world->body_count(); ++b) {
      auto* model = world->registry().try_get<SubspaceModel>(world->entity(b));
      if (!model) continue;
      auto& sys = world->registry().get<UnifiedSystem>(world->entity(b));
      const SolverComparison c = compare_reduced_solvers(*model, sys, 21);
      std::printf("body '%s': unified system %d unknowns in %d domain blocks, %ld entries on its pattern (%ld of them in "
                  "%d runs in full-space rows and columns)\n"
                  "  block Cholesky (domain order): %d fill blocks, %ld factor nonzeros, %.3f ms factor+solve\n"
                  "  CHOLMOD (its own ordering):     %ld factor nonzeros, %.3f ms factor+solve\n"
                  "  dense LU:                       %.3f ms factor+solve; max relative difference CHOLMOD vs block %.1e\n",
                  world->body_name(b).c_str(), c.dimension, c.blocks, c.pattern_entries, c.run_entries, c.pattern_runs, c.block_fill, c.block_factor_nonzeros, c.block_ms,
                  c.cholmod_factor_nonzeros, c.cholmod_ms, c.lu_ms, c.max_difference);
      if (c.schur_ms >= 0)
        std::printf("  Schur complement (LDL^T of the full-space block, %d coupled columns): %ld factor nonzeros, "
                    "%.3f ms factor+solve; max relative difference vs block %.1e\n",
                    c.schur_columns, c.schur_factor_nonzeros, c.schur_ms, c.schur_difference);
    }
    if (!so->csv.empty()) {
      std::ostringstream csv;
      csv << "system,stage,median_ms,mean_ms\n";
      for (const auto& t : world->scheduler().timings())
        csv << t.name << ',' << t.stage << ',' << t.median_ms << ',' << t.mean_ms << '\n';
      auto st = write_file_atomic(so->csv, csv.str());
      if (!st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
  });

  struct CubOpts {
    std::string scene, csv, png;
    std::vector<std::string> sets;
    std::vector<int> samples = {5, 10, 20, 40, 80, 160};
    int held_out = 20;
  };
  auto co = std::make_shared<CubOpts>();
  CLI::App* cb = bench->add_subcommand("cubature", "held-out cubature error against sample count, uniform vs non-uniform (paper Fig. 5)");
  cb->add_option("scene", co->scene, "scene file (TOML) with a body in domains")->required();
  cb->add_option("--set", co->sets, "override a scene key");
  cb->add_option("--samples", co->samples, "sample budgets per rule (default 5 10 20 40 80 160)");
  cb->add_option("--held-out", co->held_out, "held-out poses (another seed), default 20")->check(CLI::Range(1, 100000));
  cb->add_option("--csv", co->csv, "write the table as CSV");
  cb->add_option("--png", co->png, "draw the chart with gnuplot");
  cb->callback([co, &exit_code] {
    auto world = load_world(co->scene, co->sets);
    if (!world) {
      exit_code = 2;
      return;
    }
    int body = -1;
    for (int b = 0; b < world->body_count() && body < 0; ++b)
      if (world->registry().try_get<SubspaceModel>(world->entity(b))) body = b;
    if (body < 0) {
      std::fprintf(stderr, "error: %s: no body is simulated in domains (method subspace, multidomain or twostep)\n", co->scene.c_str());
      exit_code = 2;
      return;
    }
    Registry& reg = world->registry();
    const Entity e = world->entity(body);
    auto load = load_scene(co->scene, co->sets);
    CubatureSettingsDesc base = load.ok() ? load->bodies[body].cubature : CubatureSettingsDesc{};
    const auto held = sample_training_poses(reg, e, co->held_out, base.seed + 1000);
    std::ostringstream csv;
    csv << "samples,domain_max,domain_mean,uniform_max,uniform_mean,nonuniform_max,nonuniform_mean,training_s,optimization_s\n";
    std::printf("%8s %12s %12s %12s %12s %12s %12s\n", "samples", "domain max", "domain mean", "uniform max", "uniform mean", "nonunif max", "nonunif mean");
    for (int n : co->samples) {
      CubatureSettingsDesc s = base;
      s.domain = DomainCubature::Optimized;
      s.interface = InterfaceCubature::Nonuniform;
      s.samples = n;
      s.tolerance = 0.0;
      auto cub = bake_cubature(reg, e, s);
      if (!cub.ok()) {
        std::fprintf(stderr, "error: %s\n", cub.error().to_string().c_str());
        exit_code = 3;
        return;
      }
      double dmax = 0, dsum = 0, umax = 0, usum = 0, nmax = 0, nsum = 0;
      for (std::size_t d = 0; d < cub->domain.size(); ++d) {
        const double err = domain_rule_error(reg, e, static_cast<int>(d), cub->domain[d], held);
        dmax = std::max(dmax, err), dsum += err;
      }
      int groups = 0;
      for (std::size_t g = 0; g < cub->group.size(); ++g) {
        if (cub->group[g].elements.empty()) continue;
        ElementRule uniform = cub->group[g];
        uniform.component_weights.clear();
        const double eu = group_rule_error(reg, e, static_cast<int>(g), uniform, held);
        const double en = group_rule_error(reg, e, static_cast<int>(g), cub->group[g], held);
        umax = std::max(umax, eu), usum += eu, nmax = std::max(nmax, en), nsum += en, ++groups;
      }
      const double nd = std::max<double>(1, cub->domain.size()), ng = std::max(1, groups);
      std::printf("%8d %12.5f %12.5f %12.5f %12.5f %12.5f %12.5f\n", n, dmax, dsum / nd, umax, usum / ng, nmax, nsum / ng);
      csv << n << ',' << dmax << ',' << dsum / nd << ',' << umax << ',' << usum / ng << ',' << nmax << ',' << nsum / ng
          << ',' << cub->training_seconds << ',' << cub->optimization_seconds << '\n';
    }
    std::string csv_path = co->csv;
    if (csv_path.empty() && !co->png.empty()) csv_path = co->png + ".csv";
    if (!csv_path.empty()) {
      auto st = write_file_atomic(csv_path, csv.str());
      if (!st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
        return;
      }
    }
    if (!co->png.empty()) {
      // gnuplot draws into a temporary file that is renamed only when it succeeded.
      const std::string tmp = co->png + ".tmp.png";
      const std::string script =
          "set terminal png size 800,500; set output '" + tmp + "'; set logscale xy; set grid;"
          "set key bottom left; set datafile separator ','; set xlabel 'samples per rule';"
          "set ylabel 'held-out relative error'; set title 'cubature error (paper Fig. 5)';"
          "plot '" + csv_path + "' using 1:2 skip 1 with linespoints title 'domain (worst)',"
          " '' using 1:4 skip 1 with linespoints title 'interface uniform (worst)',"
          " '' using 1:6 skip 1 with linespoints title 'interface non-uniform (worst)'";
      const std::string cmd = "gnuplot -e \"" + script + "\" 2>&1";
      if (std::system(cmd.c_str()) != 0 || std::rename(tmp.c_str(), co->png.c_str()) != 0) {
        std::remove(tmp.c_str());
        std::fprintf(stderr, "error: gnuplot could not draw %s (is gnuplot installed?)\n", co->png.c_str());
        exit_code = 4;
      }
    }
  });

  CLI::App* full = bench->add_subcommand("full", "full-space backward Euler ms/step on tet meshes");
  full->add_option("meshes", o->meshes, "tet mesh files (.msh .node/.ele .veg)")->required();
  full->add_option("--steps", o->steps, "timed steps after one warm-up step (default 12)")->check(CLI::Range(1, 1000000));
  full->add_option("--solver", o->solver, "auto (default), cholmod or ldlt")->check(CLI::IsMember({"auto", "cholmod", "ldlt"}));
  full->add_option("--dt", o->dt, "time step, s (default 1/60)")->check(CLI::Range(1e-9, 10.0));
  full->add_option("--csv", o->csv, "also write the table as CSV");
  full->callback([o, &exit_code] {
    std::vector<FullBenchRow> rows;
    for (const auto& path : o->meshes) {
      Warnings w;
      auto mesh = load_tet_mesh(path, w);
      if (!mesh.ok()) {
        std::fprintf(stderr, "error: %s\n", mesh.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      const Mat3X& X = mesh->rest_positions;
      const Vec3 lo = X.rowwise().minCoeff(), hi = X.rowwise().maxCoeff();
      int axis = 0;
      (hi - lo).maxCoeff(&axis);
      const double L = (hi - lo)[axis];
      SceneDesc scene;
      scene.path = "bench";
      scene.settings.dt = o->dt;
      scene.settings.gravity = Vec3::Zero();
      scene.settings.gravity[(axis + 1) % 3] = -9.81;
      scene.settings.linear_solver = o->solver == "ldlt"      ? SparseBackend::SimplicialLdlt
                                     : o->solver == "cholmod" ? SparseBackend::Cholmod
                                                              : SparseBackend::Auto;
      BodyDesc b;
      b.name = "body";
      b.mesh.path = path;
      b.material.density = 1000.0;
      b.material.youngs_modulus = 20.0 * 1000.0 * 9.81 * L;
      PinDesc pin{lo.array() - 1.0, hi.array() + 1.0};
      pin.box_max[axis] = lo[axis] + 0.05 * L;
      b.pins.push_back(pin);
      scene.bodies.push_back(b);
      Warnings ww;
      auto world = World::create(scene, ww);
      if (!world.ok()) {
        std::fprintf(stderr, "error: %s\n", world.error().to_string().c_str());
        exit_code = 2;
        return;
      }
      World& wd = *world.value();
      std::vector<double> ms;
      std::vector<int> newton;
      for (int s = 0; s <= o->steps; ++s) {
        const auto t0 = std::chrono::steady_clock::now();
        StepStatus st = wd.step();
        const double dt_ms =
            std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        if (st.failed()) {
          std::fprintf(stderr, "error: %s: step %d failed: %s\n", path.c_str(), s, st.message.c_str());
          exit_code = 3;
          return;
        }
        if (s == 0) continue;  // warm-up: first factorization, page faults
        ms.push_back(dt_ms);
        newton.push_back(wd.stats().last_newton_iterations);
      }
      FullBenchRow r;
      r.mesh = path;
      r.vertices = mesh->vertex_count();
      r.tets = mesh->tet_count();
      r.median_ms = median(ms);
      r.min_ms = *std::min_element(ms.begin(), ms.end());
      r.max_ms = *std::max_element(ms.begin(), ms.end());
      double sum = 0;
      for (int k : newton) sum += k;
      r.mean_newton = sum / newton.size();
      r.max_newton = *std::max_element(newton.begin(), newton.end());
      rows.push_back(r);
      std::fprintf(stderr, "%s: %d steps done\n", path.c_str(), o->steps);
    }
    std::ostringstream csv;
    csv << "method,mesh,vertices,tets,solver,steps,median_ms,min_ms,max_ms,mean_newton,max_newton\n";
    std::printf("%-48s %8s %8s %8s %10s %10s %10s %8s\n", "mesh", "verts", "tets", "solver",
                "median ms", "min ms", "max ms", "newton");
    for (const auto& r : rows) {
      std::printf("%-48s %8d %8d %8s %10.2f %10.2f %10.2f %4.1f/%d\n", r.mesh.c_str(), r.vertices,
                  r.tets, o->solver.c_str(), r.median_ms, r.min_ms, r.max_ms, r.mean_newton, r.max_newton);
      csv << "full," << r.mesh << ',' << r.vertices << ',' << r.tets << ',' << o->solver << ','
          << o->steps << ',' << r.median_ms << ',' << r.min_ms << ',' << r.max_ms << ','
          << r.mean_newton << ',' << r.max_newton << '\n';
    }
    if (!o->csv.empty()) {
      auto st = write_file_atomic(o->csv, csv.str());
      if (!st.ok()) {
        std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
        exit_code = 4;
      }
    }
  });
  add_bench_stability_command(*bench, exit_code);  // bench_stability.cpp
  add_bench_peer_command(*bench, exit_code);       // bench_peer.cpp
  add_bench_pareto_command(*bench, exit_code);     // bench_pareto.cpp
  add_bench_tables_command(*bench, exit_code);     // bench_tables.cpp
  add_bench_energy_command(*bench, exit_code);     // bench_energy.cpp
  add_bench_soak_command(*bench, exit_code);       // bench_soak.cpp
  add_bench_scaling_command(*bench, exit_code);    // bench_scaling.cpp
  add_bench_bodies_command(*bench, exit_code);     // bench_bodies.cpp
  add_bench_sleep_command(*bench, exit_code);      // bench_sleep.cpp
}

}  // namespace quilt::cli
