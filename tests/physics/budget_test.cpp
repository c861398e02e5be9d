// Error budgets (issue 18): `[body.budget] error = E` makes the bake choose per-domain modes,
// Newton iterations and the cubature tolerance. The choice is searched on the budget protocol
// (random forces under the scene's gravity); it is checked here on another one — the scene's
// own sag from rest, longer than the protocol — against an independent full-space run, on an
// unstructured TetGen bar the defaults were not tuned on. The cache of the choice is untrusted
// input: every truncation and every changed byte is refused, and a refused file is searched
// again, never used.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <numeric>
#include <random>

#include "quilt/components/budget.hpp"
#include "quilt/components/subspace_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "systems/world/budget_search.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

// A clamped unstructured bar (~1K tets) in three plane domains, StVK E = 1e7, h = 1/60.
SceneDesc bar_scene(double target, bool cubature, const std::string& scratch) {
  SceneDesc s = test::budget_bar_scene("budget_mesh", scratch);
  BodyDesc& b = s.bodies[0];
  if (target > 0) b.budget.error = target;
  if (cubature) {
    b.cubature.domain = DomainCubature::Optimized;
    b.cubature.interface = InterfaceCubature::Uniform;
  }
  return s;
}

std::unique_ptr<World> build(const SceneDesc& s, Warnings* warnings = nullptr) {
  Warnings w;
  auto r = World::create(s, warnings ? *warnings : w);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? std::move(r.value()) : nullptr;
}

// RMS over `steps` steps of the sag from rest of every vertex's distance to the full-space
// run of the same scene, over the rest bounding-box diagonal (the pareto's measure).
double sag_error(World& model, const SceneDesc& scene, int steps) {
  auto ref = build(test::full_space_twin(scene));
  if (!ref) return 1e300;
  const Mat3X rest = ref->positions(0);
  const double diagonal = (rest.rowwise().maxCoeff() - rest.rowwise().minCoeff()).norm();
  double sum2 = 0.0;
  long count = 0;
  for (int s = 0; s < steps; ++s) {
    EXPECT_FALSE(ref->step().failed());
    EXPECT_FALSE(model.step().failed());
    sum2 += (model.positions(0) - ref->positions(0)).colwise().squaredNorm().sum();
    count += rest.cols();
  }
  return std::sqrt(sum2 / count) / diagonal;
}

int total_modes(const BudgetReport& r) { return std::accumulate(r.modes.begin(), r.modes.end(), 0); }

void clear(const std::string& dir) {
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().extension() != ".toml") fs::remove(e.path());
}

TEST(Budget, TheChoiceMeetsItsTargetOnTheScenesOwnSag) {
  struct Case {
    double target;
    bool cubature, single_domain;
  };
  for (const Case& k : {Case{1e-2, true, true}, Case{3e-3, false, false}}) {
    SCOPED_TRACE("target " + std::to_string(k.target) + (k.cubature ? ", cubature" : ", exact forces") +
                 (k.single_domain ? "" : ", the body's three domains"));
    SceneDesc scene = bar_scene(k.target, k.cubature, "budget_sag");
    scene.bodies[0].budget.single_domain = k.single_domain;
    clear(scene.bake_dir);
    auto w = build(scene);
    ASSERT_TRUE(w);
    const BudgetReport* r = w->registry().try_get<BudgetReport>(w->entity(0));
    ASSERT_NE(r, nullptr);
    EXPECT_TRUE(r->met) << r->predicted_error;
    EXPECT_LE(r->predicted_error, k.target);
    EXPECT_EQ(r->cubature, k.cubature);
    if (!k.single_domain) EXPECT_EQ(r->modes.size(), 3u);
    // Cheaper than the model it searched down from.
    EXPECT_LT(total_modes(*r), static_cast<int>(r->modes.size()) * scene.bodies[0].budget.max_modes);
    // The body runs what the report says: its domains' mode counts.
    const SubspaceModel& m = w->registry().get<SubspaceModel>(w->entity(0));
    EXPECT_EQ(m.modes, r->modes);
    EXPECT_EQ(m.newton_iterations, r->newton_iterations);
    // On another protocol (1.5 s of sag from rest, no random loads): within 1.25× the target.
    const double e = sag_error(*w, scene, 90);
    std::string modes;
    for (int c : r->modes) modes += (modes.empty() ? "" : " ") + std::to_string(c);
    std::printf("target %.0e%s: modes [%s], %d Newton, predicted %.3e, sag error %.3e (%.2f x target)\n", k.target,
                k.cubature ? " cubature" : "", modes.c_str(), r->newton_iterations, r->predicted_error, e, e / k.target);
    EXPECT_LE(e, 1.25 * k.target);
  }
}

TEST(Budget, TheEstimatedReferenceChoosesWhatTheFullSpaceRunChooses) {
  // The same search against the full-space run of the protocol and against its estimate (the
  // finest model's run, corrected): the same counts, and errors that agree to a small share of
  // the target (the estimate is 6.5e-5 off full space on armadillo_101k, 2.4e-4 on the hammock).
  std::vector<BudgetReport> reports;
  for (BudgetReferenceKind kind : {BudgetReferenceKind::Full, BudgetReferenceKind::Estimated}) {
    SceneDesc s = bar_scene(1e-2, false, "budget_reference");
    s.bodies[0].budget.single_domain = false;
    s.bodies[0].budget.reference = kind;
    clear(s.bake_dir);
    auto w = build(s);
    ASSERT_TRUE(w);
    reports.push_back(w->registry().get<BudgetReport>(w->entity(0)));
  }
  const BudgetReport &full = reports[0], &estimated = reports[1];
  std::printf("full-space reference: %.3e (finest %.3e, %.2f s); estimated: %.3e (finest %.3e, %.2f s)\n",
              full.predicted_error, full.finest_error, full.reference_seconds, estimated.predicted_error,
              estimated.finest_error, estimated.reference_seconds);
  EXPECT_EQ(estimated.modes, full.modes);
  EXPECT_EQ(estimated.newton_iterations, full.newton_iterations);
  EXPECT_NEAR(estimated.predicted_error, full.predicted_error, 0.02 * full.target);
  EXPECT_NEAR(estimated.finest_error, full.finest_error, 0.02 * full.target);
}

TEST(Budget, TheSceneProtocolMeasuresTheScenesOwnRunAgainstFullSpace) {
  // protocol = "scene": the search's runs are the scene's own (the bar pushed up at 0.3 m/s and
  // sagging, 45 steps, no loads), so what it predicts is the error an independent full-space run
  // of the scene measures afterwards: exactly with the full-space reference, to the estimate's
  // own error with the estimated one (which starts from the push here, not from rest).
  for (BudgetReferenceKind kind : {BudgetReferenceKind::Full, BudgetReferenceKind::Estimated}) {
    const bool full = kind == BudgetReferenceKind::Full;
    SCOPED_TRACE(full ? "full-space reference" : "estimated reference");
    SceneDesc s = bar_scene(1e-2, false, "budget_scene_protocol");
    BodyDesc& b = s.bodies[0];
    b.budget.single_domain = false;
    b.budget.protocol = BudgetProtocolKind::Scene;
    b.budget.reference = kind;
    b.budget.reference_steps = 0;  // the scene's steps
    b.initial.velocity = Vec3(0.0, 0.0, 0.3);
    s.settings.steps = 45;
    clear(s.bake_dir);
    auto w = build(s);
    ASSERT_TRUE(w);
    const BudgetReport r = w->registry().get<BudgetReport>(w->entity(0));
    EXPECT_TRUE(r.met) << r.predicted_error;
    const double e = sag_error(*w, s, 45);
    std::printf("%s: modes", full ? "full" : "estimated");
    for (int m : r.modes) std::printf(" %d", m);
    std::printf(", %d Newton; predicted %.4e, the scene against full space %.4e\n", r.newton_iterations,
                r.predicted_error, e);
    if (full) {
      EXPECT_NEAR(r.predicted_error, e, 1e-9 * e);
    } else {
      EXPECT_NEAR(r.predicted_error, e, 0.01 * e);
    }
  }
}

TEST(Budget, ATighterTargetNeverBuysFewerModes) {
  std::vector<int> totals;
  for (double target : {3e-2, 1e-2, 3e-3}) {
    SceneDesc s = bar_scene(target, false, "budget_monotone");
    s.bodies[0].budget.single_domain = false;  // counts compare on one partition
    clear(s.bake_dir);
    auto w = build(s);
    ASSERT_TRUE(w);
    const BudgetReport& r = w->registry().get<BudgetReport>(w->entity(0));
    EXPECT_LE(r.predicted_error, target);
    totals.push_back(total_modes(r));
  }
  EXPECT_LE(totals[0], totals[1]);
  EXPECT_LE(totals[1], totals[2]);
  EXPECT_LT(totals[0], totals[2]);  // the targets are a decade apart: the counts must differ
}

TEST(Budget, AnUnmeetableTargetWarnsAndKeepsTheFinestModel) {
  SceneDesc s = bar_scene(1e-6, false, "budget_unmeetable");
  clear(s.bake_dir);
  s.bodies[0].budget.max_modes = 4;
  Warnings warnings;
  auto w = build(s, &warnings);
  ASSERT_TRUE(w);
  const BudgetReport& r = w->registry().get<BudgetReport>(w->entity(0));
  EXPECT_FALSE(r.met);
  EXPECT_EQ(r.modes, (std::vector<int>{4, 4, 4}));
  bool named = false;
  for (const auto& m : warnings) named = named || m.find("cannot be met") != std::string::npos;
  EXPECT_TRUE(named);
}

TEST(Budget, TheChoiceIsCachedReloadedBitExactAndAHostileFileIsSearchedAgain) {
  SceneDesc scene = bar_scene(1e-2, true, "budget_cache");
  scene.bodies[0].budget.single_domain = false;  // one partition: the file, not the search, is tested
  clear(scene.bake_dir);
  auto first = build(scene);
  ASSERT_TRUE(first);
  const BudgetReport a = first->registry().get<BudgetReport>(first->entity(0));
  EXPECT_FALSE(a.from_cache);
  const fs::path file = fs::path(scene.bake_dir) / a.file;
  ASSERT_TRUE(fs::exists(file)) << file;

  auto second = build(scene);
  ASSERT_TRUE(second);
  const BudgetReport& b = second->registry().get<BudgetReport>(second->entity(0));
  EXPECT_TRUE(b.from_cache);
  EXPECT_EQ(b.modes, a.modes);
  EXPECT_EQ(b.predicted_error, a.predicted_error);
  for (int s = 0; s < 20; ++s) {
    ASSERT_FALSE(first->step().failed());
    ASSERT_FALSE(second->step().failed());
  }
  EXPECT_EQ((first->positions(0) - second->positions(0)).cwiseAbs().maxCoeff(), 0.0);

  // One changed byte: refused by name, searched again to the same choice, the file rewritten.
  std::string bytes;
  {
    std::ifstream in(file, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::string bad = bytes;
  bad[bad.size() / 2] ^= 0x10;
  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out << bad;
  }
  Warnings warnings;
  auto third = build(scene, &warnings);
  ASSERT_TRUE(third);
  const BudgetReport& c = third->registry().get<BudgetReport>(third->entity(0));
  EXPECT_FALSE(c.from_cache);
  EXPECT_EQ(c.modes, a.modes);
  bool named = false;
  for (const auto& m : warnings) named = named || (m.find("not a usable budget file") != std::string::npos &&
                                                   m.find(a.file) != std::string::npos);
  EXPECT_TRUE(named);

  // A well-formed file (checksum and all) naming more domains than the body has: its counts do
  // not fit the partition, so the body is searched again rather than built from it.
  {
    std::ifstream in(file, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  std::uint64_t key = 0;
  std::memcpy(&key, bytes.data() + 12, 8);
  auto parsed = load_budget_file_bytes(bytes, key, "x");
  ASSERT_TRUE(parsed.ok()) << parsed.error().to_string();
  BudgetReport forged = parsed.value();
  forged.domain_count = 0;     // the body's own three planes
  forged.modes = {5, 5};       // ... given two counts

  {
    std::ofstream out(file, std::ios::binary | std::ios::trunc);
    out << budget_file_bytes(key, forged);
  }
  Warnings w4;
  auto fourth = build(scene, &w4);
  ASSERT_TRUE(fourth);
  EXPECT_EQ(fourth->registry().get<BudgetReport>(fourth->entity(0)).modes, a.modes);
  bool refit = false;
  for (const auto& m : w4) refit = refit || m.find("does not fit the body") != std::string::npos;
  EXPECT_TRUE(refit);
}

TEST(Budget, AnAutomaticDomainCountIsOneOfItsCandidates) {
  SceneDesc s = bar_scene(3e-2, false, "budget_auto_count");
  clear(s.bake_dir);
  s.bodies[0].partition.method = PartitionMethod::Metis;
  s.bodies[0].budget.domain_counts = {1, 2};
  auto w = build(s);
  ASSERT_TRUE(w);
  const BudgetReport& r = w->registry().get<BudgetReport>(w->entity(0));
  EXPECT_TRUE(r.domain_count == 1 || r.domain_count == 2) << r.domain_count;
  EXPECT_EQ(static_cast<int>(r.modes.size()), r.domain_count);
  EXPECT_EQ(static_cast<int>(w->registry().get<SubspaceModel>(w->entity(0)).modes.size()), r.domain_count);
  EXPECT_TRUE(r.met);
}

TEST(Budget, TheFileRefusesEveryTruncationAndEveryChangedByte) {
  BudgetReport r;
  r.target = 1e-2, r.modes = {7, 0, 12}, r.linear_modes = 15, r.newton_iterations = 3;
  r.cubature_tolerance = 0.02, r.cubature = true, r.predicted_error = 8e-3, r.exact_error = 6e-3;
  r.finest_error = 2e-4, r.predicted_ms = 0.2, r.finest_ms = 3.0, r.reference_seconds = 1.5;
  r.search_seconds = 4.0, r.simulations = 9, r.met = true;
  const std::uint64_t key = 0x1234abcd5678ef00ull;
  const std::string bytes = budget_file_bytes(key, r);
  auto back = load_budget_file_bytes(bytes, key, "b.qbudget");
  ASSERT_TRUE(back.ok()) << back.error().to_string();
  EXPECT_EQ(back->modes, r.modes);
  EXPECT_EQ(back->newton_iterations, 3);
  EXPECT_EQ(back->predicted_error, r.predicted_error);
  EXPECT_TRUE(back->met && back->cubature);
  auto other_key = load_budget_file_bytes(bytes, key + 1, "b.qbudget");
  ASSERT_FALSE(other_key.ok());
  EXPECT_NE(other_key.error().to_string().find("b.qbudget"), std::string::npos);
  for (std::size_t n = 0; n < bytes.size(); ++n)
    EXPECT_FALSE(load_budget_file_bytes(bytes.substr(0, n), key, "b.qbudget").ok()) << n;
  for (std::size_t i = 0; i < bytes.size(); ++i) {
    std::string b = bytes;
    b[i] = static_cast<char>(b[i] ^ 0x01);
    EXPECT_FALSE(load_budget_file_bytes(b, key, "b.qbudget").ok()) << i;
  }
}

// Against brute force over every combination: the greedy allocation meets the allowance, and
// on decaying curves (what truncation errors are) costs no more than 10% above the optimum.
TEST(Budget, CheapestModesIsCloseToTheBruteForceOptimum) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.2, 0.9);
  auto cost = [](const std::vector<int>& r) {
    double c = 0;
    for (int m : r) c += (m + 6) * (m + 6);
    return c;
  };
  for (int trial = 0; trial < 40; ++trial) {
    std::vector<std::vector<double>> curves(3);
    for (auto& c : curves) {
      const double w = std::pow(10.0, 4.0 * u(rng) - 2.0), decay = u(rng);
      for (int r = 0; r <= 8; ++r) c.push_back(w * std::pow(decay, r) * (r == 8 ? 0.0 : 1.0));
    }
    const double allowance = 1e-3 * std::pow(10.0, 3.0 * u(rng));
    const std::vector<int> g = cheapest_modes(curves, allowance);
    double err = 0;
    for (int d = 0; d < 3; ++d) err += curves[d][g[d]];
    EXPECT_LE(err, allowance);
    double best = 1e300;
    for (int a = 0; a <= 8; ++a)
      for (int b = 0; b <= 8; ++b)
        for (int c = 0; c <= 8; ++c)
          if (curves[0][a] + curves[1][b] + curves[2][c] <= allowance) best = std::min(best, cost({a, b, c}));
    EXPECT_LE(cost(g), 1.10 * best) << "trial " << trial;
  }
}

TEST(Budget, AChoiceWhoseRulesFailedKeepsExactForces) {
  // resolve_budget reports cubature = false when every tolerance's rules failed on the protocol
  // (armadillo_101k as one domain of 29 modes went unstable with them): the body is then built
  // with exact forces, not with the rules that failed.
  SceneDesc s = bar_scene(1e-2, true, "budget_rules_failed");
  BudgetReport c;
  c.modes = {4, 4, 0};
  c.newton_iterations = 3;
  c.cubature_tolerance = 0.02;
  c.cubature = true;
  BodyDesc with = apply_budget(s.bodies[0], c);
  EXPECT_EQ(with.cubature.domain, DomainCubature::Optimized);
  EXPECT_EQ(with.cubature.interface, InterfaceCubature::Uniform);
  c.cubature = false;
  BodyDesc without = apply_budget(s.bodies[0], c);
  EXPECT_EQ(without.cubature.domain, DomainCubature::Exact);
  EXPECT_EQ(without.cubature.interface, InterfaceCubature::Exact);
  EXPECT_EQ(without.basis.domain_modes.size(), 3u);
  EXPECT_EQ(without.newton_iterations, 3);
}

TEST(Budget, SceneKeysAreCheckedByName) {
  const std::string head = R"([[body]]
name = "bar"
mesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }
method = "multidomain"
)";
  const std::string domains = R"([body.domains]
method = "planes"
planes = [[1.0, 0.0, 0.0, 0.5]]
)";
  const std::string base = head + domains;
  auto refused = [&](const std::string& extra, const std::string& key) {
    // Keys of [[body]] itself go before its first sub-table.
    auto s = parse_scene(extra.find('[') == std::string::npos ? head + extra + domains : base + extra, "bar.toml", {});
    ASSERT_FALSE(s.ok()) << extra;
    EXPECT_NE(s.error().to_string().find(key), std::string::npos) << s.error().to_string();
  };
  refused("[body.budget]\nerror = 0.0\n", "body.bar.budget.error");
  refused("[body.budget]\nerror = 0.7\n", "body.bar.budget.error");
  refused("[body.budget]\nmax_ms = 1.0\n", "error");
  refused("[body.budget]\nerror = 0.01\nmax_modes = 0\n", "body.bar.budget.max_modes");
  refused("[body.budget]\nerror = 0.01\nreference_steps = 2\n", "body.bar.budget.reference_steps");
  refused("[body.budget]\nerror = 0.01\nmax_ms = -1\n", "body.bar.budget.max_ms");
  refused("[body.budget]\nerror = 0.01\nlevels = 3\n", "levels");
  refused("[body.budget]\nerror = 0.01\nreference = \"exact\"\n", "body.bar.budget.reference");
  refused("newton_iterations = -1\n", "body.bar.newton_iterations");
  auto ok = parse_scene(head + "newton_iterations = 3\n" + domains + "[body.budget]\nerror = 0.01\nmax_modes = 12\n", "bar.toml", {});
  ASSERT_TRUE(ok.ok()) << ok.error().to_string();
  EXPECT_EQ(ok->bodies[0].budget.error, 0.01);
  EXPECT_EQ(ok->bodies[0].budget.max_modes, 12);
  EXPECT_EQ(ok->bodies[0].newton_iterations, 3);
  EXPECT_EQ(ok->bodies[0].budget.reference, BudgetReferenceKind::Estimated);
  auto full_reference = parse_scene(base + "[body.budget]\nerror = 0.01\nreference = \"full\"\n", "bar.toml", {});
  ASSERT_TRUE(full_reference.ok()) << full_reference.error().to_string();
  EXPECT_EQ(full_reference->bodies[0].budget.reference, BudgetReferenceKind::Full);
  EXPECT_EQ(ok->bodies[0].budget.protocol, BudgetProtocolKind::Loads);
  auto scene_protocol = parse_scene(base + "[body.budget]\nerror = 0.01\nprotocol = \"scene\"\n", "bar.toml", {});
  ASSERT_TRUE(scene_protocol.ok()) << scene_protocol.error().to_string();
  EXPECT_EQ(scene_protocol->bodies[0].budget.protocol, BudgetProtocolKind::Scene);
  refused("[body.budget]\nerror = 0.01\nprotocol = \"sag\"\n", "body.bar.budget.protocol");
  const std::string metis = "[[body]]\nname = \"bar\"\nmesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }\n"
                            "[body.domains]\nmethod = \"metis\"\n";
  auto counted = parse_scene(metis + "count = \"auto\"\ncandidates = [1, 4]\n[body.budget]\nerror = 0.01\n", "bar.toml", {});
  ASSERT_TRUE(counted.ok()) << counted.error().to_string();
  EXPECT_EQ(counted->bodies[0].budget.domain_counts, (std::vector<int>{1, 4}));
  for (const auto& [text, key] : std::vector<std::pair<std::string, std::string>>{
           {"count = \"auto\"\ncandidates = [1, 4]\n", "body.bar.domains"},  // no budget
           {"count = \"auto\"\n[body.budget]\nerror = 0.01\n", "body.bar.domains.count"},
           {"count = \"many\"\n", "body.bar.domains.count"},
           {"count = \"auto\"\ncandidates = [0]\n[body.budget]\nerror = 0.01\n", "body.bar.domains.candidates"},
           {"count = 3\ncandidates = [1, 4]\n", "body.bar.domains.candidates"}}) {
    auto s = parse_scene(metis + text, "bar.toml", {});
    ASSERT_FALSE(s.ok()) << text;
    EXPECT_NE(s.error().to_string().find(key), std::string::npos) << s.error().to_string();
  }
  auto full = parse_scene("[[body]]\nname = \"bar\"\nmesh = { box = [1.0, 0.1, 0.1], cells = [4, 1, 1] }\n"
                          "[body.budget]\nerror = 0.01\n",
                          "bar.toml", {});
  ASSERT_FALSE(full.ok());
  EXPECT_NE(full.error().to_string().find("subspace, multidomain and twostep"), std::string::npos);
}

}  // namespace
}  // namespace quilt
