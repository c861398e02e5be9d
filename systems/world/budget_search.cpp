#include "systems/world/budget_search.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <random>
#include <sstream>

#include "quilt/components/basis.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/pins.hpp"
#include "quilt/components/reduced_state.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/io/bake_cache.hpp"
#include "quilt/engine/io/budget_file.hpp"
#include "quilt/engine/io/cubature_cache.hpp"
#include "quilt/engine/util/hash.hpp"
#include "quilt/engine/util/profile.hpp"
#include "systems/bake/basis_construction.hpp"
#include "systems/bake/body_bake.hpp"
#include "systems/step/fixed_modes.hpp"
#include "systems/world/body_builders.hpp"
#include "systems/world/budget_estimate.hpp"

namespace quilt {

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
const double kInf = std::numeric_limits<double>::infinity();

// The training protocol's forces (reduced_training.cpp): a random acceleration of up to 2 g
// per domain, held 12 steps. (Before protocol revision 2 each load was held 11 of its 12 steps,
// a held force's duration being (12 − ½)h; the linearised estimate needs the loads exactly.)
constexpr int kStepsPerForce = 12;
constexpr int kProtocolRevision = 2;
// The search's own revision, in the choice's key: a cached choice of an older search is searched
// again. 2: the equal-count bisection runs the compiled counts only.
constexpr int kSearchRevision = 2;
// Of the budget, what the mode search may use when cubature is to be added after it: first
// 0.9 (the default rules add −5% … +5% to the exact-force error on the beams, the hammock and
// armadillo_101k; at 0.8 the hammock at 1e-2 could not take one domain of 19–30 modes, 9.7–8.6e-3
// on the protocol), then, where those rules miss the budget at all three tolerances, 0.8 (on
// armadillo_101k at 1e-2 the one domain's did: with 0.9 alone the search fell back to 11 domains
// at 2.17 ms/step against 0.88). The second pass reuses the first's runs.
constexpr double kModeShareFirst = 0.9;
constexpr double kModeShare = 0.8;
// Runs of the allowance search before the search takes max_modes everywhere.
constexpr int kMaxAllowanceRuns = 7;
// Steps timed per candidate (after its protocol run).
constexpr int kTimedSteps = 9;

bool wants_cubature(const CubatureSettingsDesc& c) {
  return c.domain != DomainCubature::Exact || c.interface != InterfaceCubature::Exact;
}

/// One body's run of the budget protocol.
struct Run {
  double error = kInf;           ///< RMS / diagonal against the reference (inf: failed)
  double ms = 0.0;               ///< median ms/step after the first
  std::vector<std::vector<VecX>> q;  ///< per step, per domain (recorded on request)
  std::string failure;
};

/// The budget protocol of one body and its reference.
struct Protocol {
  int steps = 0;
  double dt = 0.0, diagonal = 1.0;
  std::vector<Mat3X> accel;      ///< per force change: 3 × n, m/s² (empty: the scene protocol, no loads)
  VecX v0;                       ///< the start's velocities (3n; empty: at rest)
  std::vector<Mat3X> reference;  ///< full-space positions after each step (run or estimated)
  FemModel fem;                  ///< the full-space body: its masses load it, the estimate linearises it
  Pins pins;
  Vec3 gravity = Vec3::Zero();
  /// With an estimated reference: the run it corrected (max_modes, three Newton iterations,
  /// exact forces, q recorded; its error is the correction's size) and its partition's domain
  /// count (−1: none), so that partition's search need not run the same model again.
  Run finest3;
  int finest3_domain_count = -1;
  std::vector<int> finest3_modes;
  /// That model's bases by bake file name, as the bake folder holds them: its partition's search
  /// builds the same finest model, and takes them even under --force (they are this search's
  /// own, made moments before; building them again cost 11 s of armadillo_101k's search).
  std::map<std::string, std::string> finest3_bakes;
};

/// The external force (3n, N) of protocol step `step`: its load and gravity.
VecX protocol_force(const Protocol& p, int step) {
  const Eigen::Index n = static_cast<Eigen::Index>(p.fem.vertex_mass.size());
  VecX f(3 * n);
  for (Eigen::Index v = 0; v < n; ++v) {
    const Vec3 a = p.accel.empty() ? p.gravity : Vec3(p.accel[static_cast<std::size_t>(step / kStepsPerForce)].col(v) + p.gravity);
    f.segment<3>(3 * v) = p.fem.vertex_mass[v] * a;
  }
  return f;
}

VecX flat(const Mat3X& x) { return Eigen::Map<const VecX>(x.data(), x.size()); }

/// The protocol's loads: per force change, an acceleration field a(x) = a₀ + A ξ, ξ = (x − centre)
/// ./ half-extent of the rest bounding box (each component in [−1, 1]), with |a₀| and each column
/// of A up to 2 g in random directions. Smooth and the same whatever the partition (so domain
/// counts compare on one reference); it bends, twists and stretches the body as a whole.
std::vector<Mat3X> protocol_loads(const Mat3X& rest, int steps, int seed) {
  std::mt19937_64 rng(static_cast<std::uint64_t>(seed));
  auto uniform = [&] { return static_cast<double>(rng() >> 11) * 0x1.0p-53; };
  auto random_vector = [&](double scale) {
    Vec3 a(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
    return Vec3(a * (scale * uniform() / std::max(a.norm(), 1e-12)));
  };
  const Vec3 lo = rest.rowwise().minCoeff(), hi = rest.rowwise().maxCoeff();
  const Vec3 centre = 0.5 * (lo + hi), half = (0.5 * (hi - lo)).cwiseMax(1e-12);
  std::vector<Mat3X> out;
  for (int s = 0; s < steps; s += kStepsPerForce) {
    const Vec3 a0 = random_vector(2.0 * 9.81);
    Mat3 A;
    for (int c = 0; c < 3; ++c) A.col(c) = random_vector(2.0 * 9.81);
    Mat3X a(3, rest.cols());
    for (Eigen::Index v = 0; v < rest.cols(); ++v)
      a.col(v) = a0 + A * (rest.col(v) - centre).cwiseQuotient(half);
    out.push_back(std::move(a));
  }
  return out;
}

/// Runs `world`'s body 0 through the protocol; compares each step's positions with the
/// reference (`compare`) or appends them to `record`.
Run run_protocol(World& world, const Protocol& p, bool record_q, bool compare, std::vector<Mat3X>* record = nullptr,
                 const std::function<void(double)>& on_step = {}, bool timed = true) {
  Run run;
  std::vector<double> ms;
  double sum2 = 0.0;
  long count = 0;
  const Registry& reg = world.registry();
  const SubspaceModel* model = reg.try_get<SubspaceModel>(world.entity(0));
  for (int s = 0; s < p.steps; ++s) {
    if (s % kStepsPerForce == 0 && !p.accel.empty()) {
      world.clear_forces(0);
      const Mat3X& acc = p.accel[static_cast<std::size_t>(s / kStepsPerForce)];
      for (int v = 0; v < static_cast<int>(p.fem.vertex_mass.size()); ++v)
        (void)world.apply_vertex_force(0, v, p.fem.vertex_mass[v] * acc.col(v), kStepsPerForce * p.dt);
    }
    const auto t0 = Clock::now();
    const StepStatus st = world.step();
    const double t = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (st.failed()) {
      run.failure = "step " + std::to_string(s) + " failed: " + st.message;
      run.error = kInf;
      return run;
    }
    if (s > 0) ms.push_back(t);
    if (record_q && model) {
      std::vector<VecX> qs;
      for (Entity de : model->domains) qs.push_back(reg.get<ReducedState>(de).q);
      run.q.push_back(std::move(qs));
    }
    if (record) record->push_back(world.positions(0));
    if (on_step) on_step(static_cast<double>(s + 1) / p.steps);
    if (compare) {
      const Mat3X x = world.positions(0);
      const double d2 = (x - p.reference[static_cast<std::size_t>(s)]).colwise().squaredNorm().sum();
      if (!std::isfinite(d2)) {
        run.failure = "non-finite positions at step " + std::to_string(s);
        return run;
      }
      sum2 += d2, count += x.cols();
    }
  }
  // The protocol holds a force on every vertex, which a scene does not: the reported cost is
  // that of a few steps after the loads are released (a step's cost does not depend on the state).
  if (compare && !timed) ms.clear();
  if (compare && timed) {
    world.clear_forces(0);
    ms.clear();
    for (int s = 0; s < kTimedSteps; ++s) {
      const auto t0 = Clock::now();
      const StepStatus st = world.step();
      if (st.failed()) {
        // A model that fails just after the protocol is not a choice (armadillo_101k as one
        // domain of 29 modes with cubature went unstable at step 49 of its scene).
        run.failure = "timed step " + std::to_string(s) + " after the protocol failed: " + st.message;
        run.error = kInf;
        return run;
      }
      ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
    }
  }
  run.ms = ms.empty() ? 0.0 : median(ms);
  run.error = count > 0 ? std::sqrt(sum2 / count) / p.diagonal : 0.0;
  return run;
}

// Squared truncation error of each domain's run for r = 0..R: Σ_t ‖U[:, r:] q[r:]‖² (the
// frame's rotation leaves the norm alone), made non-increasing in r.
std::vector<std::vector<double>> truncation_curves(const std::vector<std::vector<VecX>>& q,
                                                   const std::vector<const MatX*>& U) {
  std::vector<std::vector<double>> curves(U.size());
  for (std::size_t d = 0; d < U.size(); ++d) {
    const int R = static_cast<int>(U[d]->cols());
    std::vector<double>& c = curves[d];
    c.assign(static_cast<std::size_t>(R) + 1, 0.0);
    for (const auto& step : q) {
      const VecX& qd = step[d];
      for (int r = 0; r < R; ++r) c[static_cast<std::size_t>(r)] += (U[d]->rightCols(R - r) * qd.tail(R - r)).squaredNorm();
    }
    for (int r = R - 1; r >= 0; --r) c[static_cast<std::size_t>(r)] = std::max(c[static_cast<std::size_t>(r)], c[static_cast<std::size_t>(r) + 1]);
  }
  return curves;
}

// "<stem>.<16 hex>.<ext>" → the key.
bool key_from_name(const std::string& name, std::uint64_t& key) {
  const auto dot = name.rfind('.');
  if (dot == std::string::npos || dot < 17 || name[dot - 17] != '.') return false;
  const std::string hex = name.substr(dot - 16, 16);
  char* end = nullptr;
  key = std::strtoull(hex.c_str(), &end, 16);
  return end == hex.c_str() + 16;
}


}  // namespace

BodyDesc apply_budget(const BodyDesc& desc, const BudgetReport& c) {
  BodyDesc d = desc;
  d.budget = BudgetDesc{};
  if (c.domain_count > 0) {
    // A candidate count of 1 is one domain (METIS wants two parts or more).
    d.partition.method = c.domain_count == 1 ? PartitionMethod::Single : PartitionMethod::Metis;
    d.partition.count = c.domain_count;
  }
  d.basis.modes = c.modes.empty() ? d.basis.modes : std::max(1, *std::max_element(c.modes.begin(), c.modes.end()));
  d.basis.linear_modes = c.linear_modes;
  d.basis.domain_modes.clear();
  for (int k = 0; k < static_cast<int>(c.modes.size()); ++k) d.basis.domain_modes.emplace_back(k, c.modes[k]);
  d.newton_iterations = c.newton_iterations;
  d.cubature.tolerance = c.cubature_tolerance;
  // A choice without cubature where the body asked for it: its rules failed on the protocol.
  if (!c.cubature) d.cubature.domain = DomainCubature::Exact, d.cubature.interface = InterfaceCubature::Exact;
  return d;
}

std::vector<int> cheapest_modes(const std::vector<std::vector<double>>& curves, double allowance2) {
  std::vector<int> r(curves.size(), 0);
  double total = 0.0;
  for (const auto& c : curves) total += c.front();
  auto cost = [](int m) { return static_cast<double>((m + 6) * (m + 6)); };
  while (total > allowance2) {
    int best = -1;
    double best_rate = -1.0;
    for (std::size_t d = 0; d < curves.size(); ++d) {
      const int m = r[d];
      // Look ahead a few modes: a curve can be flat for one mode and fall at the next (a
      // symmetric pair), which a one-mode rate would never buy.
      for (int k = 1; k <= 4 && m + k < static_cast<int>(curves[d].size()); ++k) {
        const double rate = (curves[d][m] - curves[d][m + k]) / (cost(m + k) - cost(m));
        if (rate > best_rate) best_rate = rate, best = static_cast<int>(d);
      }
    }
    if (best < 0) break;  // every domain at its largest count
    // Take one mode of the best domain (the look-ahead only ranks).
    total -= curves[best][r[best]] - curves[best][r[best] + 1];
    ++r[best];
  }
  return r;
}

namespace {

/// What one partition's search needs from the caller.
struct SearchContext {
  const SceneDesc& sub;          ///< the scene runs are built in (bodies replaced)
  const CreateOptions& options;
  const Protocol& protocol;
  Warnings& warnings;
  std::function<void(const std::string&, double)> progress;  ///< fraction of this search
  bool first_world = true;       ///< only the first world's warnings are the body's
  /// The estimated reference was made by this search on this partition, so its finest bases
  /// (Protocol::finest3_bakes) are this partition's finest model's. (A detail level shares
  /// level 0's reference but caps its own modes: its finest model is another bake.)
  bool own_reference = false;
};

Result<std::unique_ptr<World>> make_world(SearchContext& ctx, const BodyDesc& d, const CreateOptions& o) {
  SceneDesc s = ctx.sub;
  s.bodies = {d};
  Warnings w;
  auto made = World::create(s, w, o);
  if (ctx.first_world)
    for (auto& m : w) ctx.warnings.push_back(m);
  ctx.first_world = false;
  return made;
}

/// The search on one partition (`base`'s, or METIS into `domain_count` when > 0): the choice and,
/// in `bakes`, its bases and rules by file name.
Result<BudgetReport> search_partition(SearchContext& ctx, const BodyDesc& base, int domain_count,
                                      std::map<std::string, std::string>& bakes) {
  const BudgetDesc& budget = base.budget;
  const int R = budget.max_modes;
  const int L = pool_linear_modes(base.basis, R);
  const bool cubature = wants_cubature(base.cubature);
  const int newton0 = base.newton_iterations > 0 ? base.newton_iterations
                      : ctx.sub.settings.newton_iterations > 0 ? ctx.sub.settings.newton_iterations
                                                               : 1;
  BodyDesc body = base;
  body.budget = BudgetDesc{};
  BudgetReport shape;  // what apply_budget needs for the partition
  shape.domain_count = domain_count;
  shape.linear_modes = L;
  shape.newton_iterations = newton0;
  shape.cubature_tolerance = base.cubature.tolerance;
  BodyDesc exact = body;
  exact.cubature.domain = DomainCubature::Exact;
  exact.cubature.interface = InterfaceCubature::Exact;

  // The finest model: max_modes everywhere (the scene's per-domain overrides are upper bounds
  // too), exact forces. Its bake is the one every candidate truncates.
  BodyDesc finest_desc = apply_budget(exact, shape);
  finest_desc.basis.modes = R;
  finest_desc.basis.domain_modes = base.basis.domain_modes;
  for (auto& [d, m] : finest_desc.basis.domain_modes) m = std::min(m, R);
  CreateOptions finest_options = ctx.options;
  if (ctx.own_reference && !ctx.protocol.finest3_bakes.empty()) {
    for (const auto& [name, bytes] : ctx.protocol.finest3_bakes) finest_options.bakes[name] = bytes;
    finest_options.force_bake = false;
  }
  finest_options.bake_progress = [&](const std::string&, const std::string& stage, double f) { ctx.progress(stage, 0.1 * f); };
  auto finest_made = make_world(ctx, finest_desc, finest_options);
  if (!finest_made.ok()) return finest_made.error();
  World& finest = *finest_made.value();
  const Registry& freg = finest.registry();
  const Entity fe = finest.entity(0);
  const SubspaceModel& fmodel = freg.get<SubspaceModel>(fe);
  const PartitionData& part = *freg.get<Partition>(fe).data;
  const TetMesh& mesh = freg.get<TetMesh>(fe);
  const int D = part.domain_count();
  if (fmodel.vertex_mass.size() != ctx.protocol.fem.vertex_mass.size())
    return Error{"", 0, "", "the budget search needs a body whose domains cover its own vertices"};
  std::vector<const BasisData*> full_bases;
  for (Entity de : fmodel.domains) full_bases.push_back(freg.get<Basis>(de).data.get());
  std::vector<int> cap(static_cast<std::size_t>(D));
  for (int d = 0; d < D; ++d) cap[d] = static_cast<int>(full_bases[d]->U.cols());

  // The bases of a choice: leading columns of the finest (exact: the pool is the same, and the
  // PCA's columns and their re-orthonormalisation nest), under the name its own bake would have.
  const std::vector<char>& fixed = freg.get<Pins>(fe).is_pinned;
  auto hand_over_bases = [&](const BudgetReport& c, std::map<std::string, std::string>& into) {
    const BodyDesc d = apply_budget(body, c);
    const std::uint64_t bkey = compute_bake_key(mesh, base.material, fixed, part, d.basis);
    std::vector<BasisData> bases;
    for (int k = 0; k < D; ++k) {
      BasisData b;
      b.U = full_bases[k]->U.leftCols(c.modes[k]);
      b.pool_singular_values = full_bases[k]->pool_singular_values.head(
          std::min<Eigen::Index>(full_bases[k]->pool_singular_values.size(), c.modes[k] + 1));
      bases.push_back(std::move(b));
    }
    const std::string name = bake_file_name(base.name, bkey, ".qbake");
    into[name] = bake_cache_bytes(bkey, bases);
    return name;
  };

  BudgetReport report = shape;
  report.target = budget.error;
  report.cubature = cubature;
  int simulations = 0;
  // A candidate: its counts, Newton iterations and (when `with_cubature`) tolerance, built with
  // its bases handed over, run on the protocol.
  // Exact-force runs by (counts, Newton iterations): the searches below can land on the same
  // counts twice (two allowances, or a uniform count the curves chose too).
  std::map<std::pair<std::vector<int>, int>, Run> runs;
  auto evaluate = [&](const BudgetReport& c, bool with_cubature, bool record_q, std::unique_ptr<World>* keep) -> Run {
    const bool memo = !with_cubature && !record_q && !keep;
    if (memo)
      if (auto it = runs.find({c.modes, c.newton_iterations}); it != runs.end()) return it->second;
    ++simulations;
    CreateOptions o;
    o.bakes = ctx.options.bakes;
    hand_over_bases(c, o.bakes);
    auto made = make_world(ctx, apply_budget(with_cubature ? body : exact, c), o);
    if (!made.ok()) {
      Run r;
      r.failure = made.error().to_string();
      return r;
    }
    // With cubature to come, an exact-force candidate's cost is never reported (the chosen
    // model is timed with its rules), so its timed steps are skipped: 9 of a run's 69 steps at
    // one second of 60 Hz, 13% of the search's reduced runs. The finest (q recorded) is timed.
    const bool timed = !cubature || with_cubature || record_q;
    Run r = run_protocol(*made.value(), ctx.protocol, record_q, true, nullptr, {}, timed);
    if (keep) *keep = std::move(made.value());
    if (memo) runs[{c.modes, c.newton_iterations}] = r;
    return r;
  };

  // The mode shares tried: the first whose model meets the budget with its rules wins.
  const std::vector<double> shares = cubature ? std::vector<double>{kModeShareFirst, kModeShare} : std::vector<double>{1.0};
  // Newton iterations are decided at the smaller share (three if one misses it).
  const double least_mode_budget = shares.back() * budget.error;
  BudgetReport c = report;
  c.modes = cap;
  ctx.progress("max_modes, exact forces", 0.15);
  Run top = evaluate(c, false, true, nullptr);
  if (top.error > least_mode_budget && newton0 < 3) {
    BudgetReport c3 = c;
    c3.newton_iterations = 3;
    ctx.progress("max_modes, 3 Newton iterations", 0.25);
    const bool have3 = ctx.protocol.finest3_domain_count == domain_count && ctx.protocol.finest3_modes == c3.modes &&
                       !ctx.protocol.finest3.q.empty();
    Run top3 = have3 ? ctx.protocol.finest3 : evaluate(c3, false, true, nullptr);
    if (top3.error < top.error) top = std::move(top3), c = c3;
  }
  if (!std::isfinite(top.error)) return Error{"", 0, "", "the model at max_modes failed on the budget protocol: " + top.failure};
  report.finest_error = top.error;
  report.finest_ms = top.ms;
  // Per-domain truncation curves of the finest run and the counts' cost: the same for every share.
  std::vector<const MatX*> U;
  for (const BasisData* b : full_bases) U.push_back(&b->U);
  const auto curves = truncation_curves(top.q, U);
  auto count_cost = [](const std::vector<int>& m) {
    double x = 0;
    for (int r : m) x += (r + 6.0) * (r + 6.0);
    return x;
  };
  // Each model whose rules a share trained, with its outcome: a later share that lands on the
  // same counts and Newton iterations would train the same rules and miss again.
  std::map<std::pair<std::vector<int>, int>, BudgetReport> trained;
  const BudgetReport report0 = report;
  BudgetReport fallback;
  for (double share : shares) {
    const double mode_budget = share * budget.error;
    report = report0;
    BudgetReport chosen = c;
    double chosen_error = top.error;
    if (top.error <= mode_budget) {
      const double n_samples = static_cast<double>(ctx.protocol.steps) * mesh.vertex_count();
      auto counts_for = [&](double allowance) {
        const double a = allowance * ctx.protocol.diagonal;
        return cheapest_modes(curves, a * a * n_samples);
      };
      // The allowance: the largest a whose counts meet the mode share, found by simulating. The
      // simulated error rises with a but lies well above it (a domain's missing deformation moves
      // everything beyond it: ×4–60 on the hammock and armadillo_101k), roughly as a power of a
      // (≈ a^0.5 on both), so a bracketed secant on log error against log a finds it in 3–5 runs
      // where halving from the mode share took up to 8 (its last, finest runs the dearest).
      // Runs start at the mode share.
      double fail_a = 0.0, ok_a = 0.0, fail_e = 0.0, ok_e = 0.0, prev_fail_a = 0.0, prev_fail_e = 0.0;
      double a = mode_budget;
      std::vector<int> ok_modes, fail_modes;
      for (int k = 0; k < kMaxAllowanceRuns; ++k) {
        BudgetReport cand = c;
        cand.modes = counts_for(a);
        ctx.progress("modes for allowance " + std::to_string(a), 0.3 + 0.04 * k);
        const Run r = evaluate(cand, false, false, nullptr);
        if (r.error <= mode_budget) {
          if (ok_a == 0.0 || a > ok_a) chosen = cand, chosen_error = r.error, ok_a = a, ok_e = r.error, ok_modes = cand.modes;
        } else {
          prev_fail_a = fail_a, prev_fail_e = fail_e;
          fail_a = a, fail_e = std::isfinite(r.error) ? r.error : 1.0, fail_modes = cand.modes;
        }
        if (ok_a > 0.0 && fail_a == 0.0) break;  // the mode share itself met it
        // Done when the bracket's two counts cost within 15% of each other: the allowance is a
        // poor measure of closeness, the curves being flat in places (the hammock's one domain:
        // allowances 1.4× apart gave 19 modes, failing, and 35).
        if (ok_a > 0.0 && (count_cost(ok_modes) <= 1.15 * count_cost(fail_modes) || fail_a < 1.02 * ok_a)) break;
        double next;
        const double slope_guess = 0.5;
        if (ok_a > 0.0) {
          const double p = std::clamp(std::log(fail_e / ok_e) / std::log(fail_a / ok_a), 0.1, 2.0);
          next = ok_a * std::pow(mode_budget / ok_e, 1.0 / p);
          // Safeguard: well inside the bracket, so it shrinks every run.
          const double lo = ok_a * std::pow(fail_a / ok_a, 0.2), hi = ok_a * std::pow(fail_a / ok_a, 0.8);
          next = std::clamp(next, lo, hi);
        } else {
          const double p = prev_fail_a > 0.0 && prev_fail_e > fail_e
                               ? std::clamp(std::log(prev_fail_e / fail_e) / std::log(prev_fail_a / fail_a), 0.1, 2.0)
                               : slope_guess;
          // Aim a little under the share (0.9 of it) so the next run is likelier to meet it.
          next = std::clamp(fail_a * std::pow(0.9 * mode_budget / fail_e, 1.0 / p), fail_a / 64.0, fail_a / 1.5);
        }
        if (counts_for(next) == cand.modes) {
          // The curves give the same counts: no run would tell anything new.
          if (ok_a > 0.0) break;
          next = fail_a / 4.0;
        }
        a = next;
      }
      // The same count in every domain, by bisection: the truncation curves measure each domain's
      // own deformation, not what it moves beyond it (a root's bending swings the whole limb), and
      // on armadillo_101k's 11 domains every allowance above failed. Whichever of the two costs
      // less wins.
      if (D > 1) {
        // Equal counts worth trying: every count below the smallest compiled one, the compiled
        // ones below R (systems/step/fixed_modes.hpp: every stage at its fixed size, the
        // coupling's too, which a group runs at a fixed size only when its owners' counts are
        // equal; between them a count has more error and no lower cost), and R. At most four
        // runs for R = 40, where bisecting every count took up to six.
        std::vector<int> equal;
        for (int k = 1; k < std::min(kFixedModeCounts[0], R); ++k) equal.push_back(k);
        for (int k : kFixedModeCounts)
          if (k < R) equal.push_back(k);
        equal.push_back(R);
        const int n_equal = static_cast<int>(equal.size());
        // lo: the largest index known to fail (−1: all rigid, assumed to), hi: the smallest
        // known to meet (the last: max_modes, the run above).
        int lo = -1, hi = n_equal - 1, step = 0;
        std::vector<int> best_uniform = cap;
        double best_uniform_error = top.error;
        // The bracket from the runs above, by the monotonicity the bisection assumes anyway: an
        // equal count at least a met candidate's largest meets too, one at most a failed
        // candidate's smallest fails too (on the hammock at 1e-2: two runs fewer). `hi` so
        // inferred is run before it is taken.
        for (const auto& [key, run] : runs) {
          if (key.second != c.newton_iterations || key.first.empty()) continue;
          const auto [mn, mx] = std::minmax_element(key.first.begin(), key.first.end());
          // (equal is sorted: the first entry at least mx, the last at most mn.)
          if (run.error <= mode_budget)
            hi = std::min(hi, static_cast<int>(std::lower_bound(equal.begin(), equal.end() - 1, *mx) - equal.begin()));
          else
            lo = std::max(lo, static_cast<int>(std::upper_bound(equal.begin(), equal.end(), *mn) - equal.begin()) - 1);
        }
        if (lo >= hi) lo = -1, hi = n_equal - 1;  // inconsistent (not monotone after all): the full bracket
        bool hi_run = hi == n_equal - 1;
        auto uniform = [&](int k) {
          BudgetReport cand = c;
          for (int d = 0; d < D; ++d) cand.modes[d] = std::min(equal[k], cap[d]);
          return cand;
        };
        while (hi - lo > 1) {
          const int mid = (lo + hi) / 2;
          const BudgetReport cand = uniform(mid);
          ctx.progress("uniform " + std::to_string(equal[mid]) + " modes", std::min(0.8, 0.6 + 0.03 * step++));
          const Run r = evaluate(cand, false, false, nullptr);
          if (r.error <= mode_budget) hi = mid, best_uniform = cand.modes, best_uniform_error = r.error, hi_run = true;
          else lo = mid;
        }
        if (!hi_run) {
          const BudgetReport cand = uniform(hi);
          const Run r = evaluate(cand, false, false, nullptr);
          if (r.error <= mode_budget) best_uniform = cand.modes, best_uniform_error = r.error;
        }
        if (count_cost(best_uniform) < count_cost(chosen.modes)) chosen.modes = best_uniform, chosen_error = best_uniform_error;
      }
    }
    report.modes = chosen.modes;
    report.newton_iterations = chosen.newton_iterations;
    report.exact_error = report.predicted_error = chosen_error;

    // Cubature for the chosen counts: the scene's tolerance, then a third and a ninth of it.
    const auto model_key = std::make_pair(report.modes, report.newton_iterations);
    if (cubature && trained.count(model_key)) {
      report = trained.at(model_key);
    } else if (cubature) {
      double tol = base.cubature.tolerance;
      bool any_rules = false;
      std::string rules_failure;
      for (int k = 0; k < 3; ++k) {
        BudgetReport cand = report;
        cand.cubature_tolerance = tol;
        ctx.progress("cubature at tolerance " + std::to_string(tol), 0.8 + 0.06 * k);
        std::unique_ptr<World> kept;
        const Run r = evaluate(cand, true, false, &kept);
        if (!std::isfinite(r.error)) rules_failure = r.failure;
        if (std::isfinite(r.error)) {
          any_rules = true;
          report.cubature_tolerance = tol;
          report.predicted_error = r.error;
          report.predicted_ms = r.ms;
          // Hand the trained rules to the body's own build (the bake folder has them too).
          const BakeFiles f = kept->bake_files(0);
          const auto* m = kept->registry().try_get<SubspaceModel>(kept->entity(0));
          std::uint64_t ckey = 0;
          if (m && m->cubature && !f.cubature.empty() && key_from_name(f.cubature, ckey))
            bakes[f.cubature] = cubature_cache_bytes(ckey, *m->cubature);
          if (r.error <= budget.error) break;
        }
        if (tol <= 0.0) break;
        tol /= 3.0;
      }
      if (!any_rules) {
        // Every tolerance's rules failed on the protocol (the model went unstable): the choice
        // keeps exact forces, its cost unknown but at most the finest model's, so any partition
        // whose rules held wins over it (resolve_budget warns when none did).
        report.cubature = false;
        report.predicted_ms = report.finest_ms > 0.0 ? report.finest_ms : kInf;
        report.rules_failure = rules_failure;
      }
    } else {
      // Time the chosen model (the search's runs timed other candidates).
      const Run r = evaluate(report, false, false, nullptr);
      report.predicted_ms = r.ms;
      if (std::isfinite(r.error)) report.predicted_error = r.error;
    }
    report.met = report.predicted_error <= budget.error;
    if (cubature) trained.emplace(model_key, report);
    if (report.met && report.cubature == cubature) break;
    // Met with exact forces only (the rules failed): kept in case the next share does no better.
    if (report.met && !fallback.met) fallback = report;
  }
  if (!report.met && fallback.met) report = fallback;
  report.simulations = simulations;
  hand_over_bases(report, bakes);
  return report;
}

}  // namespace

struct BudgetReference {
  std::uint64_t key = 0;
  Protocol protocol;
};

namespace {

// Newton iterations of the model the estimated reference starts from: on the paper's beam the
// single domain at 40 modes is 9.2e-3 from full space with one iteration and 3.1e-5 with three,
// and the linearised correction is only as good as the error it corrects is small.
constexpr int kEstimateNewton = 3;

/// The estimated reference (BudgetReferenceKind::Estimated) into p.reference: the finest model
/// of partition `domain_count` (0: the body's own) — max_modes in every domain, exact forces,
/// three Newton iterations — run on the protocol, each step's positions corrected by the
/// linearised full-space error of that run (budget_estimate.hpp).
Status estimated_reference(const SceneDesc& sub, const BodyDesc& base, const CreateOptions& options, int domain_count,
                           Protocol& p, const std::function<void(const std::string&, double)>& progress) {
  BudgetReport shape;
  shape.domain_count = domain_count;
  shape.linear_modes = pool_linear_modes(base.basis, base.budget.max_modes);
  shape.newton_iterations = kEstimateNewton;
  shape.cubature_tolerance = base.cubature.tolerance;
  BodyDesc body = base;
  body.budget = BudgetDesc{};
  body.cubature.domain = DomainCubature::Exact;
  body.cubature.interface = InterfaceCubature::Exact;
  BodyDesc finest = apply_budget(body, shape);
  finest.basis.modes = base.budget.max_modes;
  finest.basis.domain_modes = base.basis.domain_modes;
  for (auto& [d, m] : finest.basis.domain_modes) m = std::min(m, base.budget.max_modes);
  finest.newton_iterations = std::max(kEstimateNewton, base.newton_iterations);
  SceneDesc s = sub;
  s.bodies = {finest};
  CreateOptions o = options;
  o.bake_progress = [&](const std::string&, const std::string& stage, double f) { progress("estimated reference: " + stage, 0.1 * f); };
  Warnings ignored;
  auto made = World::create(s, ignored, o);
  if (!made.ok()) return made.error();
  std::vector<Mat3X> run;
  Run r = run_protocol(*made.value(), p, true, false, &run,
                       [&](double f) { progress("estimated reference: max_modes, 3 Newton iterations", 0.1 + 0.4 * f); });
  if (!r.failure.empty()) return Error{"", 0, "", r.failure};
  LinearizedErrorEstimate est(p.fem, p.pins, p.dt, p.fem.assembly->rest_x, p.v0);
  p.reference.clear();
  for (std::size_t k = 0; k < run.size(); ++k) {
    if (!est.observe(flat(run[k]), protocol_force(p, static_cast<int>(k))))
      return Error{"", 0, "", "the linearised correction failed at step " + std::to_string(k)};
    p.reference.push_back(run[k] + Eigen::Map<const Mat3X>(est.error().data(), 3, run[k].cols()));
    progress("estimated reference: linearised correction", 0.5 + 0.5 * static_cast<double>(k + 1) / run.size());
  }
  // Measured against what it produced, the run's error is the correction's size.
  r.error = std::sqrt(est.sum_squared_error() / (static_cast<double>(run.size()) * run[0].cols())) / p.diagonal;
  if (finest.newton_iterations == kEstimateNewton) {
    const Registry& reg = made.value()->registry();
    const Entity e = made.value()->entity(0);
    p.finest3_modes = reg.get<SubspaceModel>(e).modes;
    p.finest3 = std::move(r), p.finest3_domain_count = domain_count;
    add_bases_bake(reg, e, p.finest3_bakes);  // for that partition's search (Protocol::finest3_bakes)
  }
  return Ok{};
}

}  // namespace

Result<BudgetReport> resolve_budget(const SceneDesc& scene, const BodyDesc& desc, const CreateOptions& options,
                                    Warnings& warnings, std::map<std::string, std::string>& bakes,
                                    std::shared_ptr<const BudgetReference>* shared) {
  const auto t_start = Clock::now();
  const BudgetDesc& budget = desc.budget;
  const std::string where = scene.path + ": body." + desc.name + ".budget";
  auto blame = [&](const std::string& why) { return Error{scene.path, 0, "body." + desc.name + ".budget", why}; };
  // A description made in code is checked as the scene parser checks one.
  if (desc.method == BodyMethod::Full || desc.method == BodyMethod::Springs)
    return blame("a budget chooses a reduced model: it applies to methods subspace, multidomain and twostep");
  if (!desc.attachments.empty())
    return blame("a budget's full-space reference does not model attachments to rigid bodies; give the modes by hand");
  if (desc.partition.has_full_space())
    return blame("a budget does not yet choose modes around full-space domains ([[body.full_space]], full_space_interfaces); "
                 "give the modes by hand");
  if (!(budget.error > 0.0 && budget.error < 0.5) || budget.max_modes < 1 || budget.max_modes > 200 ||
      (budget.reference_steps != 0 && (budget.reference_steps < 4 || budget.reference_steps > 2000)) ||
      !(budget.max_ms >= 0.0) || budget.domain_counts.size() > 16)
    return blame("error must lie in (0, 0.5), max_modes in [1, 200], reference_steps in [4, 2000] (or 0), max_ms >= 0, "
                 "at most 16 domain counts");
  for (int k : budget.domain_counts)
    if (k < 1 || k > 1000) return blame("domain counts lie in [1, 1000]");
  auto progress = [&](const std::string& stage, double f) {
    if (options.bake_progress) options.bake_progress(desc.name, "budget: " + stage, f);
  };

  // The scene every run of the search is built in: this body alone, no rigid bodies, no
  // contact, the scene's dt and gravity; at rest for the loads (the protocol starts there), at
  // the scene's start velocities for the scene protocol.
  const bool scene_protocol = budget.protocol == BudgetProtocolKind::Scene;
  SceneDesc sub;
  sub.path = scene.path;
  sub.key_lines = scene.key_lines;
  sub.settings = scene.settings;
  sub.bake_dir = scene.bake_dir;
  BodyDesc base = desc;
  base.contact_enabled = false;
  base.sleep_auto = false;
  base.sleep.enabled = false;
  if (!scene_protocol) base.initial.velocity = base.initial.angular_velocity = Vec3::Zero();

  // The full-space body: the reference, and the mesh, masses and pins the key is made of.
  BodyDesc full = base;
  full.budget = BudgetDesc{};
  full.method = BodyMethod::Full;
  full.has_domains = false;
  full.cubature = CubatureSettingsDesc{};
  SceneDesc full_scene = sub;
  full_scene.bodies = {full};
  Warnings ignored;
  auto full_made = World::create(full_scene, ignored, CreateOptions{});
  if (!full_made.ok()) return blame("the full-space reference could not be built: " + full_made.error().to_string());
  World& fw = *full_made.value();
  const TetMesh& mesh = fw.registry().get<TetMesh>(fw.entity(0));

  // The protocol's steps: given, or one second (the scene's own steps for the scene protocol).
  const int one_second = std::max(24, static_cast<int>(std::ceil(1.0 / scene.settings.dt - 1e-9)));
  const int steps = budget.reference_steps > 0 ? budget.reference_steps
                    : scene_protocol              ? std::clamp(scene.settings.steps, 4, 2000)
                                                  : one_second;

  // What the choice depends on: the body (mesh, pins, material, damping, partition, basis,
  // cubature), the protocol and solver settings, the budget. A change to any of them searches again.
  Hasher hk;
  hk.value(kBudgetFormatVersion).value(kProtocolRevision).value(kSearchRevision).matrix(mesh.rest_positions).vector(mesh.tets);
  hk.vector(fw.registry().get<Pins>(fw.entity(0)).is_pinned);
  hk.value(static_cast<int>(desc.method)).value(static_cast<int>(desc.material.model)).value(desc.material.youngs_modulus);
  hk.value(desc.material.poisson_ratio).value(desc.material.density).value(desc.damping.alpha).value(desc.damping.beta);
  const PartitionSettings& ps = desc.partition;
  hk.value(desc.has_domains).value(static_cast<int>(ps.method)).value(ps.count).value(ps.seed);
  for (const auto& pl : ps.planes) hk.matrix(pl);
  for (const auto& [lo, hi] : ps.boxes) hk.matrix(lo).matrix(hi);
  hk.string(ps.labels_path).vector(ps.label_values).vector(budget.domain_counts).value(budget.single_domain);
  if (!ps.labels_path.empty() && std::filesystem::exists(ps.labels_path)) {
    std::ifstream in(ps.labels_path, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    hk.string(ss.str());
  }
  hk.value(static_cast<int>(desc.basis.method)).value(static_cast<int>(desc.basis.region)).value(desc.basis.linear_modes);
  hk.vector(desc.basis.domain_modes);
  // Whether the bases were asked for spin modes (whether they act, which depends on the pins,
  // is in the candidates' own bake keys; here a pinned body's budget is only rebaked once).
  if (desc.basis.spin_modes) hk.string("spin_modes");
  hk.value(budget.error).value(budget.max_ms).value(budget.max_modes).value(budget.reference_steps);
  hk.value(static_cast<int>(budget.reference));
  // The scene protocol's own inputs: its steps (the scene's, when not given) and start velocities.
  if (scene_protocol) hk.string("scene protocol").value(steps).matrix(base.initial.velocity).matrix(base.initial.angular_velocity);
  hk.value(scene.settings.dt).matrix(scene.settings.gravity).value(scene.settings.newton_iterations).value(desc.newton_iterations);
  hk.value(static_cast<int>(scene.settings.inertia)).value(static_cast<int>(scene.settings.tangent));
  hk.value(static_cast<int>(scene.settings.angular_momentum)).value(scene.settings.newton_tolerance);
  const auto& cs = desc.cubature;
  hk.value(static_cast<int>(cs.domain)).value(static_cast<int>(cs.interface)).value(cs.samples).value(cs.tolerance);
  hk.value(cs.training_poses).value(static_cast<int>(cs.training)).value(cs.seed).value(static_cast<int>(cs.fit)).value(static_cast<int>(cs.linear)).value(cs.min_samples);
  const std::uint64_t key = hk.digest();
  const std::string file = bake_file_name(desc.name, key, ".qbudget");
  const std::string path = scene.bake_dir.empty() ? std::string() : (std::filesystem::path(scene.bake_dir) / file).string();

  // A valid earlier choice: memory first (a game's asset pack), then the bake folder. Its bases
  // and rules are there too (written by the search); the body's build checks that they fit.
  if (!options.force_bake) {
    const std::string* bytes = nullptr;
    std::string from_file;
    if (auto it = options.bakes.find(file); it != options.bakes.end()) {
      bytes = &it->second;
    } else if (!path.empty() && std::filesystem::exists(path)) {
      std::ifstream in(path, std::ios::binary);
      std::stringstream ss;
      ss << in.rdbuf();
      from_file = ss.str();
      bytes = &from_file;
    }
    if (bytes) {
      auto cached = load_budget_file_bytes(*bytes, key, path.empty() ? file : path);
      if (cached.ok()) {
        cached->from_cache = true;
        cached->file = file;
        return cached;
      }
      warnings.push_back(cached.error().to_string() + "; searching again");
    }
  }

  // Every partition's bases start from the same whole-body pool: built once for the search.
  const WholeBodyPoolReuse pools;
  // The partitions searched: the body's own (0) or the METIS candidates, then one domain.
  std::vector<int> counts = budget.domain_counts;
  if (counts.empty()) counts = {0};
  const bool single_already = !desc.has_domains || desc.partition.method == PartitionMethod::Single ||
                              std::find(counts.begin(), counts.end(), 1) != counts.end();
  if (budget.single_domain && !single_already) counts.push_back(1);

  // The protocol and its reference, or the one an earlier search of this body (its
  // finer detail level) ran on the same mesh, material, pins, steps, loads and gravity.
  Hasher hr;
  hr.value(kProtocolRevision).matrix(mesh.rest_positions).vector(mesh.tets).vector(fw.registry().get<Pins>(fw.entity(0)).is_pinned);
  hr.value(static_cast<int>(desc.material.model)).value(desc.material.youngs_modulus).value(desc.material.poisson_ratio);
  hr.value(desc.material.density).value(desc.damping.alpha).value(desc.damping.beta).value(scene.settings.dt);
  hr.matrix(scene.settings.gravity).value(steps).value(desc.cubature.seed).value(static_cast<int>(budget.reference));
  if (scene_protocol) hr.string("scene protocol").matrix(base.initial.velocity).matrix(base.initial.angular_velocity);
  // (An estimated reference is built from the first searched partition's finest model; the
  // detail levels share level 0's, the most accurate, whatever partition and caps theirs have.)
  const std::uint64_t reference_key = hr.digest();
  double reference_seconds = 0.0;
  std::shared_ptr<const BudgetReference> made_reference;
  bool made_here = false;
  if (shared && *shared && (*shared)->key == reference_key) {
    made_reference = *shared;
  } else {
    made_here = true;
    auto fresh = std::make_shared<BudgetReference>();
    fresh->key = reference_key;
    Protocol& p = fresh->protocol;
    p.steps = steps;
    p.dt = scene.settings.dt;
    p.fem = fw.registry().get<FemModel>(fw.entity(0));
    p.pins = fw.registry().get<Pins>(fw.entity(0));
    p.gravity = scene.settings.gravity;
    if (scene_protocol) p.v0 = flat(fw.velocities(0));
    else p.accel = protocol_loads(mesh.rest_positions, p.steps, desc.cubature.seed);
    p.diagonal = (mesh.rest_positions.rowwise().maxCoeff() - mesh.rest_positions.rowwise().minCoeff()).norm();
    const auto t0 = Clock::now();
    bool run_full = budget.reference == BudgetReferenceKind::Full;
    if (!run_full) {
      auto st = estimated_reference(sub, base, options, counts.front(), p,
                                    [&](const std::string& stage, double f) { progress(stage, 0.3 * f); });
      if (!st.ok()) {
        warnings.push_back(where + ": the estimated reference failed (" + st.error().to_string() +
                           "); running the full-space reference instead");
        p.reference.clear();
        p.finest3 = Run{};
        p.finest3_domain_count = -1;
        run_full = true;
      }
    }
    if (run_full) {
      progress("full-space reference", 0.0);
      const Run r = run_protocol(fw, p, false, false, &p.reference, [&](double f) { progress("full-space reference", 0.3 * f); });
      if (!r.failure.empty()) return blame("the full-space reference failed: " + r.failure);
    }
    reference_seconds = seconds_since(t0);
    made_reference = fresh;
    if (shared) *shared = fresh;
  }
  const Protocol& protocol = made_reference->protocol;

  // Each partition's search; the cheapest that meets the target wins (else the most accurate).
  BudgetReport best;
  std::map<std::string, std::string> best_bakes;
  bool have = false;
  int simulations = 0;
  for (std::size_t i = 0; i < counts.size(); ++i) {
    const double f0 = 0.3 + 0.7 * i / counts.size(), f1 = 0.3 + 0.7 * (i + 1) / counts.size();
    const std::string label = counts[i] > 0 ? std::to_string(counts[i]) + " domains: " : std::string();
    SearchContext ctx{sub, options, protocol, warnings,
                      [&](const std::string& stage, double f) { progress(label + stage, f0 + (f1 - f0) * f); }};
    ctx.own_reference = i == 0 && made_here;  // the reference is counts.front()'s finest model
    std::map<std::string, std::string> found;
    auto r = search_partition(ctx, base, counts[i], found);
    if (!r.ok()) return blame((counts[i] > 0 ? std::to_string(counts[i]) + " domains: " : std::string()) + r.error().to_string());
    simulations += r->simulations;
    const bool better = !have || (r->met && !best.met) ||
                        (r->met == best.met && (r->met ? r->predicted_ms < best.predicted_ms
                                                       : r->predicted_error < best.predicted_error));
    if (better) best = std::move(r.value()), best_bakes = std::move(found), have = true;
  }
  best.simulations = simulations;
  best.reference_seconds = reference_seconds;
  best.search_seconds = seconds_since(t_start);
  best.file = file;
  char buf[320];
  if (best.finest_error > (best.cubature ? kModeShare : 1.0) * budget.error) {
    std::snprintf(buf, sizeof buf, "%s: the budget error %.3g cannot be met: max_modes = %d with %d Newton iterations gives %.3g; using it",
                  where.c_str(), budget.error, budget.max_modes, best.newton_iterations, best.finest_error);
    warnings.push_back(buf);
  } else if (!best.met) {
    std::snprintf(buf, sizeof buf, "%s: the budget error %.3g is not met with cubature (%.3g at tolerance %.3g; exact forces %.3g)",
                  where.c_str(), budget.error, best.predicted_error, best.cubature_tolerance, best.exact_error);
    warnings.push_back(buf);
  }
  if (budget.max_ms > 0.0 && best.predicted_ms > budget.max_ms) {
    std::snprintf(buf, sizeof buf, "%s: the model meeting error %.3g takes %.3g ms/step here, over max_ms = %.3g",
                  where.c_str(), budget.error, best.predicted_ms, budget.max_ms);
    warnings.push_back(buf);
  }
  if (wants_cubature(desc.cubature) && !best.cubature) {
    warnings.push_back(where + ": the cubature rules failed on the budget protocol at every tolerance (" + best.rules_failure +
                       "); the choice keeps exact forces");
  }
  progress("done", 1.0);
  bakes = std::move(best_bakes);
  const std::string bytes = budget_file_bytes(key, best);
  bakes[file] = bytes;
  if (!scene.bake_dir.empty()) {
    // The chosen bases under their own name (its rules were written by the search's world), so
    // a later load finds all three files.
    for (const auto& [name, b] : bakes) {
      if (name == file || name.size() < 6 || name.compare(name.size() - 6, 6, ".qbake") != 0) continue;
      const std::string bpath = (std::filesystem::path(scene.bake_dir) / name).string();
      if (!std::filesystem::exists(bpath))
        if (auto st = write_file_atomic(bpath, b); !st.ok()) warnings.push_back("bake cache not written: " + st.error().to_string());
    }
    if (auto st = write_file_atomic(path, bytes); !st.ok()) warnings.push_back("budget file not written: " + st.error().to_string());
  }
  return best;
}

}  // namespace quilt
