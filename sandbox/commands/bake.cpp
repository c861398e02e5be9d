// quilt bake SCENE.toml [--set k=v]... [--force] [--budget E] [--export-partition FILE.ply]
#include <cmath>
#include <algorithm>
#include <cstdio>

#include "commands/commands.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "commands/common.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/basis.hpp"
#include "quilt/components/budget.hpp"
#include "quilt/components/domain.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "systems/bake/partition.hpp"

namespace quilt::cli {

void add_bake_command(CLI::App& app, int& exit_code) {
  struct Opts {
    std::string scene, ply;
    std::vector<std::string> sets;
    bool force = false;
    double budget = 0.0;
  };
  auto o = std::make_shared<Opts>();
  CLI::App* cmd = app.add_subcommand("bake", "partition bodies into domains and build their bases (cached)");
  cmd->add_option("scene", o->scene, "scene file (TOML)")->required();
  cmd->add_option("--set", o->sets, "override a scene key");
  cmd->add_flag("--force", o->force, "rebuild even when the cache is valid");
  cmd->add_option("--budget", o->budget,
                  "error budget for every reduced body ([body.budget] error: RMS vertex error over the rest "
                  "bounding-box diagonal): the bake chooses its modes, Newton iterations and cubature tolerance");
  cmd->add_option("--export-partition", o->ply, "write the first baked body's vertices coloured by domain (.ply)");
  cmd->callback([o, &exit_code] {
    auto scene = load_scene(o->scene, o->sets);
    if (!scene.ok()) {
      std::fprintf(stderr, "error: %s\n", scene.error().to_string().c_str());
      exit_code = 2;
      return;
    }
    if (o->budget != 0.0) {
      if (!(o->budget > 0.0 && o->budget < 0.5) || !std::isfinite(o->budget)) {
        std::fprintf(stderr, "error: --budget must lie in (0, 0.5), got %g\n", o->budget);
        exit_code = 2;
        return;
      }
      for (BodyDesc& b : scene->bodies) {
        if (b.method == BodyMethod::Full || b.method == BodyMethod::Springs) continue;
        if (!b.attachments.empty()) {
          std::fprintf(stderr, "error: --budget: body '%s' has attachments, which the budget's full-space reference does not model\n",
                       b.name.c_str());
          exit_code = 2;
          return;
        }
        b.budget.error = o->budget;
        b.budget.levels.clear();  // one level at E: --budget overrides the scene's levels too
        b.budget.level_distances.clear();
      }
    }
    CreateOptions opts;
    opts.force_bake = o->force;
    opts.bake_progress = [](const std::string& body, const std::string& stage, double f) {
      std::fprintf(stderr, "\rbake %s: %3.0f%%  %-40s", body.c_str(), 100 * f, stage.c_str());
      if (f >= 1.0) std::fprintf(stderr, "\n");
    };
    Warnings warnings;
    auto world = World::create(scene.value(), warnings, opts);
    print_warnings(warnings);
    if (!world.ok()) {
      std::fprintf(stderr, "error: %s\n", world.error().to_string().c_str());
      exit_code = 2;
      return;
    }
    Registry& reg = world.value()->registry();
    bool any = false;
    for (BodyId b = 0; b < world.value()->body_count(); ++b) {
      const Entity e = world.value()->entity(b);
      const Partition* part = reg.try_get<Partition>(e);
      if (!part) continue;
      any = true;
      const PartitionData& p = *part->data;
      const BakeReport& rep = reg.get<BakeReport>(e);
      std::printf("body '%s': %d domains, %zu coupling elements, %zu interfaces; partition %.3f s, bases %.3f s (%s)\n",
                  world.value()->body_name(b).c_str(), p.domain_count(), p.coupling_elements.size(),
                  p.interfaces.size(), rep.partition_seconds, rep.basis_seconds,
                  rep.from_cache ? "from cache" : "built");
      if (const auto* bud = reg.try_get<BudgetReport>(e)) {
        std::string modes;
        for (int m : bud->modes) modes += (modes.empty() ? "" : " ") + std::to_string(m);
        const auto desc = std::find_if(scene->bodies.begin(), scene->bodies.end(),
                                       [&](const BodyDesc& d) { return d.name == world.value()->body_name(b); });
        const bool on_scene = desc != scene->bodies.end() && desc->budget.protocol == BudgetProtocolKind::Scene;
        std::printf("  budget %.3g: modes [%s], %d Newton iteration%s, %s; predicted error %.3g (%s, %s), %.3g ms/step\n",
                    bud->target, modes.c_str(), bud->newton_iterations, bud->newton_iterations == 1 ? "" : "s",
                    bud->cubature ? ("cubature tolerance " + std::to_string(bud->cubature_tolerance)).c_str() : "exact forces",
                    bud->predicted_error, bud->met ? "met" : "NOT met", on_scene ? "on the scene's own run" : "on the loads protocol",
                    bud->predicted_ms);
        std::printf("    exact forces %.3g, max_modes %.3g at %.3g ms/step; search %.1f s (%d runs, reference %.1f s)%s\n",
                    bud->exact_error, bud->finest_error, bud->finest_ms, bud->search_seconds, bud->simulations,
                    bud->reference_seconds, bud->from_cache ? " when it was searched" : "");
        if (bud->from_cache) std::printf("    (choice read from %s)\n", bud->file.c_str());
        for (int k = 1; k < world.value()->level_count(b); ++k) {
          const LevelInfo li = world.value()->level_info(b, k).value();
          std::string lm;
          for (int m : li.modes) lm += (lm.empty() ? "" : " ") + std::to_string(m);
          std::printf("  level %d, budget %.3g: modes [%s], %d Newton iteration%s, %s; predicted error %.3g, %.3g ms/step\n", k,
                      li.target, lm.c_str(), li.newton_iterations, li.newton_iterations == 1 ? "" : "s",
                      li.cubature ? ("cubature tolerance " + std::to_string(li.cubature_tolerance)).c_str() : "exact forces",
                      li.predicted_error, li.predicted_ms);
        }
      }
      const BakeFiles files = world.value()->bake_files(b);
      const std::string dir = files.directory.empty() ? std::string() : files.directory + "/";
      std::printf("  bases: %s%s\n", dir.c_str(), files.bases.c_str());
      if (!files.cubature.empty()) std::printf("  cubature: %s%s\n", dir.c_str(), files.cubature.c_str());
      if (!files.budget.empty()) std::printf("  budget: %s%s\n", dir.c_str(), files.budget.c_str());
      for (std::size_t k = 0; k < files.levels.size(); ++k) {
        const BakeFiles::Level& l = files.levels[k];
        std::printf("  level %zu: %s%s, %s%s%s%s\n", k + 1, dir.c_str(), l.budget.c_str(), dir.c_str(), l.bases.c_str(),
                    l.cubature.empty() ? "" : (", " + dir).c_str(), l.cubature.c_str());
      }
      std::printf("  %6s %8s %8s %9s %6s %8s  %s\n", "domain", "verts", "elems", "interface", "modes", "anchored", "lowest frequencies (Hz)");
      std::vector<const Basis*> bases(p.domain_count(), nullptr);
      reg.view<Domain, Basis>().each([&](Entity, Domain& d, Basis& basis) {
        if (d.body == e) bases[d.index] = &basis;
      });
      for (int d = 0; d < p.domain_count(); ++d) {
        std::size_t iface = 0;
        for (const auto& in : p.interfaces)
          if (in.a == d || in.b == d) iface += in.elements.size();
        const BasisData& bd = *bases[d]->data;
        std::string freqs;
        for (Eigen::Index k = 0; k < std::min<Eigen::Index>(4, bd.frequencies_hz.size()); ++k) {
          char buf[32];
          std::snprintf(buf, sizeof buf, "%s%.4g", k ? ", " : "", bd.frequencies_hz[k]);
          freqs += buf;
        }
        if (bd.U.cols() == 0) freqs = "rigid";
        if (p.domains[d].full_space) freqs = "full space (every vertex dof)";
        std::printf("  %6d %8zu %8zu %9zu %6ld %8s  %s\n", d, p.domains[d].vertices.size(),
                    p.domains[d].elements.size(), iface, static_cast<long>(bd.U.cols()),
                    p.domains[d].anchored ? "yes" : "no", freqs.c_str());
      }
      for (const auto& in : p.interfaces)
        std::printf("  interface %d-%d: %zu elements\n", in.a, in.b, in.elements.size());
      if (const auto* model = reg.try_get<SubspaceModel>(e); model && model->cubature &&
          (!model->cubature->domain.empty() || !model->cubature->group.empty())) {
        const CubatureData& c = *model->cubature;
        std::printf("  cubature: training %.1f s, optimization %.1f s\n", c.training_seconds, c.optimization_seconds);
        for (std::size_t d = 0; d < c.domain.size(); ++d)
          if (p.domains[d].full_space) std::printf("    domain %zu: full space, exact\n", d);
          else if (bases[d]->data->U.cols() == 0) std::printf("    domain %zu: rigid, no rule\n", d);
          else std::printf("    domain %zu: %zu of %zu elements, training error %.4f\n", d, c.domain[d].elements.size(),
                      p.domains[d].elements.size(), c.domain[d].training_error);
        for (std::size_t g = 0; g < c.group.size(); ++g) {
          std::string owners;
          for (int o : model->groups[g].owners) owners += (owners.empty() ? "" : "-") + std::to_string(o);
          const auto& own = model->groups[g].owners;
          if (std::any_of(own.begin(), own.end(), [&](int o) { return p.domains[o].full_space; })) {
            std::printf("    interface %s: %zu elements, full space, exact\n", owners.c_str(), model->groups[g].elements.size());
            continue;
          }
          std::printf("    interface %s: %zu of %zu elements, training error %.4f%s\n", owners.c_str(), c.group[g].elements.size(),
                      model->groups[g].elements.size(), c.group[g].training_error,
                      c.group[g].component_weights.empty() ? "" : " (uniform; non-uniform weights per component)");
        }
      }
      if (!o->ply.empty()) {
        auto st = export_partition_ply(reg.get<TetMesh>(e), p, o->ply);
        if (!st.ok()) {
          std::fprintf(stderr, "error: %s\n", st.error().to_string().c_str());
          exit_code = 4;
          return;
        }
        std::printf("  partition written to %s\n", o->ply.c_str());
        o->ply.clear();
      }
    }
    if (!any) std::printf("no body has [body.domains]: nothing to bake\n");
  });
}

}  // namespace quilt::cli
