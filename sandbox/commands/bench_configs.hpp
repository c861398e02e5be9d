// Method configurations shared by `quilt bench pareto` and `quilt bench tables`: one scene's
// body re-declared as full space, one domain, the scene's domains with or without cubature,
// springs or two-step, each baked into its own cache file so a sweep never evicts another's bake.
#pragma once
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "quilt/components/pins.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/scene_desc.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "quilt/world.hpp"

namespace quilt::cli {

struct MethodConfig {
  BodyMethod method = BodyMethod::Multidomain;
  /// "exact": every element; "domain": optimized domain rules, interface exact;
  /// "uniform" / "nonuniform": optimized domain rules and that interface cubature.
  std::string cubature = "exact";
  int modes = 20;                ///< per domain (subspace: the one domain's)
  int samples = 200;             ///< cubature budget per rule
  double tolerance = -1;         ///< rule training tolerance; < 0: the scene's (0: the budget decides)
  double spring_stiffness = 0;   ///< N/m (springs)
  /// > 0: the scene's domains with [body.budget] error = budget (`auto` points): the bake
  /// chooses the modes, Newton iterations and tolerance; `modes` is then max_modes.
  double budget = 0;
};

/// A name unique to everything `configure` bakes from, so pareto and tables runs sharing a bake
/// folder reuse each other's bakes and never evict one another's.
inline std::string config_tag(const MethodConfig& c) {
  std::string t = std::string(to_string(c.method));
  if (c.method == BodyMethod::Full) return t;
  if (c.budget > 0) {
    char b[48];
    std::snprintf(b, sizeof b, "-auto%g-%s", c.budget, c.cubature.c_str());
    return t + b;
  }
  t += "-r" + std::to_string(c.modes);
  if (c.method == BodyMethod::Springs) {
    char k[32];
    std::snprintf(k, sizeof k, "-k%.6g", c.spring_stiffness);
    return t + k;
  }
  t += "-" + c.cubature;
  if (c.cubature != "exact") t += std::to_string(c.samples);
  if (c.tolerance >= 0) {
    char tol[32];
    std::snprintf(tol, sizeof tol, "-tol%g", c.tolerance);
    t += tol;
  }
  return t;
}

/// The row's `cubature` column: what the method config evaluates forces with.
inline std::string cubature_column(const MethodConfig& c) {
  if (c.method == BodyMethod::Full || c.method == BodyMethod::Springs) return "exact";
  return c.cubature;
}

/// `base` (a scene whose body 0 has domains) with body 0 re-declared as `c`; bakes go to
/// `bake_dir` under a name carrying config_tag(c).
inline SceneDesc configure(const SceneDesc& base, const MethodConfig& c, const std::string& bake_dir,
                           int training_poses, TrainingSource training = TrainingSource::Reduced) {
  SceneDesc s = base;
  BodyDesc& b = s.bodies.at(0);
  b.method = c.method;
  b.basis.modes = c.modes;
  b.basis.domain_modes.clear();
  // A single domain with as many DoFs as many domains needs a larger pool than the default
  // 15 linear modes + 120 derivatives; raise linear_modes only where the pool would be short.
  while (b.basis.linear_modes + b.basis.linear_modes * (b.basis.linear_modes + 1) / 2 < c.modes) ++b.basis.linear_modes;
  b.cubature = CubatureSettingsDesc{};
  b.cubature.samples = c.samples;
  b.cubature.seed = base.bodies[0].cubature.seed;
  b.cubature.fit = base.bodies[0].cubature.fit;
  b.cubature.linear = base.bodies[0].cubature.linear;
  b.cubature.min_samples = base.bodies[0].cubature.min_samples;
  b.cubature.tolerance = c.tolerance >= 0 ? c.tolerance : base.bodies[0].cubature.tolerance;
  b.cubature.training_poses = training_poses > 0 ? training_poses : base.bodies[0].cubature.training_poses;
  b.cubature.training = training;
  if (c.method == BodyMethod::Full || c.method == BodyMethod::Subspace) b.has_domains = false;
  if (c.method != BodyMethod::Full && c.method != BodyMethod::Springs && c.cubature != "exact") {
    b.cubature.domain = DomainCubature::Optimized;
    if (c.cubature == "uniform") b.cubature.interface = InterfaceCubature::Uniform;
    if (c.cubature == "nonuniform") b.cubature.interface = InterfaceCubature::Nonuniform;
  }
  if (c.method == BodyMethod::Springs) b.spring_stiffness = c.spring_stiffness;
  // The scene's own budget (e.g. a --set of reference_steps) applies to the auto points only.
  if (c.budget > 0) {
    b.budget.error = c.budget;
    b.budget.max_modes = c.modes;
  } else {
    b.budget.error = 0.0;
  }
  s.bake_dir = bake_dir;
  const std::string stem = std::filesystem::path(base.path).stem().string();
  s.path = (std::filesystem::path(bake_dir) / (stem + "-" + config_tag(c) + ".toml")).string();
  return s;
}

/// Parses every scene (with the overrides) and checks that its body 0 has [body.domains], the
/// multidomain configuration every sweep starts from; prints the first problem and returns false.
inline bool load_domain_scenes(const std::vector<std::string>& paths, const std::vector<std::string>& sets,
                               std::vector<SceneDesc>& out) {
  for (const auto& path : paths) {
    auto scene = load_scene(path, sets);
    if (!scene.ok()) {
      std::fprintf(stderr, "error: %s\n", scene.error().to_string().c_str());
      return false;
    }
    if (scene->bodies.empty() || !scene->bodies[0].has_domains) {
      std::fprintf(stderr, "error: %s: body 0 needs [body.domains] (the multidomain configuration)\n", path.c_str());
      return false;
    }
    out.push_back(std::move(scene.value()));
  }
  return true;
}

/// Creates `dir` (and parents); prints why not and returns false.
inline bool create_folder(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) std::fprintf(stderr, "error: %s: cannot create: %s\n", dir.c_str(), ec.message().c_str());
  return !ec;
}

/// Σ (r_i + 6 when free) of a body in domains, 3 × free vertices in full space.
inline int degrees_of_freedom(World& w, BodyId b) {
  if (const auto* m = w.registry().try_get<SubspaceModel>(w.entity(b))) return m->dimension;
  const auto* pins = w.registry().try_get<Pins>(w.entity(b));
  return 3 * (w.vertex_count(b) - (pins ? static_cast<int>(pins->vertices.size()) : 0));
}

struct CubatureCounts {
  int interface_tets = 0;       ///< tets of the coupling groups (exact interface cost)
  int interface_samples = 0;    ///< tets of the interface rules (= interface_tets when exact)
  int total_samples = 0;        ///< domain rules + interface rules (0 domain rules: every own tet)
};

inline CubatureCounts cubature_counts(World& w, BodyId b) {
  CubatureCounts n;
  const auto* m = w.registry().try_get<SubspaceModel>(w.entity(b));
  if (!m) return n;
  const bool springs = !m->groups.empty() && !m->groups[0].springs.empty();
  for (std::size_t g = 0; g < m->groups.size(); ++g) {
    const int tets = static_cast<int>(m->groups[g].elements.size());
    n.interface_tets += tets;
    const bool rule = m->cubature && g < m->cubature->group.size();
    n.interface_samples += rule ? static_cast<int>(m->cubature->group[g].elements.size()) : tets;
  }
  int domain = 0;
  for (std::size_t d = 0; d < m->domain_assembly.size(); ++d) {
    const bool rule = m->cubature && d < m->cubature->domain.size();
    domain += rule ? static_cast<int>(m->cubature->domain[d].elements.size())
                   : static_cast<int>(m->domain_assembly[d]->tets.size());
  }
  n.total_samples = domain + n.interface_samples;
  if (springs) n.interface_samples = 0;
  return n;
}

}  // namespace quilt::cli
