// Detail levels (issue 18): `[body.budget] levels = [3e-3, 1e-2, 3e-2]` builds nested models of
// one body, each chosen by its own budget with no domain above the next finer level's count.
// Checked on an unstructured TetGen bar (~1K tets, three plane domains) against independent
// references: each level's error against a full-space run of the same sag, the exactness of a
// switch to a finer level (positions unchanged to round-off), the energy a switch to a coarser
// level changes (exact FEM energy of the reconstructed state before and after, not the switch's
// own estimate), replays of level changes restoring bit for bit, and the distance policy.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <numeric>

#include "quilt/components/detail_levels.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/io/replay_file.hpp"
#include "quilt/engine/io/scene_toml.hpp"
#include "systems/output/replay.hpp"
#include "systems/world/detail_levels.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

const std::vector<double> kLevels = {3e-3, 1e-2, 3e-2};

// The budget tests' bar: clamped at x = 0, StVK E = 1e7, h = 1/60, three plane domains, a
// little stiffness damping so vibrations settle (what lets a deferred switch happen).
SceneDesc bar_scene(bool cubature) {
  SceneDesc s = test::budget_bar_scene("levels_mesh", cubature ? "levels_cubature" : "levels_exact");
  BodyDesc& b = s.bodies[0];
  b.name = "bar";
  b.damping.beta = 0.01;
  b.budget.levels = kLevels;
  b.budget.single_domain = false;  // the three domains at every level: per-domain nesting is tested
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

std::unique_ptr<World> full_space(const SceneDesc& scene) { return build(test::full_space_twin(scene)); }

// The exact mechanical energy of the reconstructed state: ½ Σ m |v|² + Ψ(x) − Σ m g·x.
double energy(World& w, const Vec3& g) {
  const FemModel& fem = w.registry().get<FemModel>(w.entity(0));
  const Mat3X x = w.positions(0), v = w.velocities(0);
  double e = compute_elastic_energy(*fem.assembly, Eigen::Map<const VecX>(x.data(), x.size()));
  for (Eigen::Index k = 0; k < x.cols(); ++k) e += fem.vertex_mass[k] * (0.5 * v.col(k).squaredNorm() - g.dot(x.col(k)));
  return e;
}

double elastic(World& w) {
  const FemModel& fem = w.registry().get<FemModel>(w.entity(0));
  const Mat3X x = w.positions(0);
  return compute_elastic_energy(*fem.assembly, Eigen::Map<const VecX>(x.data(), x.size()));
}

TEST(DetailLevels, LevelsNestAndEachMeetsItsTargetAgainstFullSpace) {
  for (bool cubature : {false, true}) {
    SCOPED_TRACE(cubature ? "cubature" : "exact forces");
    const SceneDesc scene = bar_scene(cubature);
    auto w = build(scene);
    ASSERT_TRUE(w);
    ASSERT_EQ(w->level_count(0), 3);
    const DetailLevels& dl = w->registry().get<DetailLevels>(w->entity(0));
    int previous_total = 1 << 30;
    for (int k = 0; k < 3; ++k) {
      const LevelInfo info = w->level_info(0, k).value();
      EXPECT_EQ(info.target, kLevels[k]);
      EXPECT_EQ(info.cubature, cubature);
      ASSERT_EQ(info.modes.size(), 3u);
      int total = 0;
      for (std::size_t d = 0; d < 3; ++d) {
        total += info.modes[d];
        if (k > 0) {
          EXPECT_LE(info.modes[d], w->level_info(0, k - 1)->modes[d]) << "level " << k << " domain " << d;
        }
        // The coarser basis lies in the finest one: PᵀP = I.
        const MatX& P = dl.levels[static_cast<std::size_t>(k)].in_finest[d];
        if (P.cols() > 0) {
          EXPECT_LT((P.transpose() * P - MatX::Identity(P.cols(), P.cols())).cwiseAbs().maxCoeff(), 1e-8);
        }
      }
      EXPECT_LE(total, previous_total);
      previous_total = total;
      // The coarser levels' searches reuse the finest one's reference, when the finest searched
      // here (the other tests of this file share its bake folder and may have cached level 0
      // while this one ran).
      const BudgetReport& choice = dl.levels[static_cast<std::size_t>(k)].choice;
      if (k > 0 && !choice.from_cache && !dl.levels[0].choice.from_cache) {
        EXPECT_EQ(choice.reference_seconds, 0.0) << "level " << k;
      }
    }
    const LevelInfo finest = w->level_info(0, 0).value();
    EXPECT_LT(previous_total, std::accumulate(finest.modes.begin(), finest.modes.end(), 0));  // targets a decade apart

    // Each level on the scene's own sag from rest (another protocol than its search's), against
    // full space: within 1.25× its target.
    for (int k = 0; k < 3; ++k) {
      auto m = build(scene);
      auto ref = full_space(scene);
      ASSERT_TRUE(m && ref);
      ASSERT_TRUE(m->set_level(0, k).value());  // at rest: nothing to drop, it applies now
      ASSERT_EQ(m->level(0), k);
      EXPECT_EQ(m->registry().get<SubspaceModel>(m->entity(0)).modes, m->level_info(0, k)->modes);
      const Mat3X rest = ref->positions(0);
      const double diagonal = (rest.rowwise().maxCoeff() - rest.rowwise().minCoeff()).norm();
      double sum2 = 0.0;
      long count = 0;
      for (int s = 0; s < 90; ++s) {
        ASSERT_FALSE(ref->step().failed());
        ASSERT_FALSE(m->step().failed());
        sum2 += (m->positions(0) - ref->positions(0)).colwise().squaredNorm().sum();
        count += rest.cols();
      }
      const double e = std::sqrt(sum2 / count) / diagonal;
      std::printf("%s level %d (target %.0e): modes [%d %d %d], sag error %.3e (%.2f x target)\n",
                  cubature ? "cubature" : "exact", k, kLevels[k], m->level_info(0, k)->modes[0], m->level_info(0, k)->modes[1],
                  m->level_info(0, k)->modes[2], e, e / kLevels[k]);
      EXPECT_LE(e, 1.25 * kLevels[k]);
    }
  }
}

int tip_vertex(World& w) {
  const Mat3X p = w.positions(0);
  Eigen::Index k = 0;
  p.row(0).maxCoeff(&k);
  return static_cast<int>(k);
}

// What a game ships: BakeFiles names every level's budget, bases and rules; given only those
// bytes (CreateOptions::bakes) and an empty bake folder, the body loads every level without
// searching or baking again, and writes nothing.
TEST(DetailLevels, BakeFilesNameEveryLevelsFilesAndTheyAloneLoadTheBody) {
  const SceneDesc scene = bar_scene(true);
  auto w = build(scene);
  ASSERT_TRUE(w);
  const BakeFiles files = w->bake_files(0);
  EXPECT_FALSE(files.budget.empty());
  EXPECT_FALSE(files.cubature.empty());
  ASSERT_EQ(files.levels.size(), 2u);
  for (const BakeFiles::Level& l : files.levels) {
    EXPECT_FALSE(l.budget.empty());
    EXPECT_FALSE(l.bases.empty());
    EXPECT_FALSE(l.cubature.empty());
    EXPECT_NE(l.budget, files.budget);
  }
  CreateOptions shipped;
  for (const std::string& f : files.all()) {
    const fs::path path = fs::path(files.directory) / f;
    ASSERT_TRUE(fs::exists(path)) << path;
    std::ifstream in(path, std::ios::binary);
    shipped.bakes[f] = std::string(std::istreambuf_iterator<char>(in), {});
  }
  EXPECT_EQ(files.all().size(), 3u + 3u * 2u);
  SceneDesc elsewhere = scene;
  elsewhere.bake_dir = test::scratch_dir("levels_shipped");
  fs::remove_all(elsewhere.bake_dir);
  fs::create_directories(elsewhere.bake_dir);
  Warnings warnings;
  auto loaded = World::create(elsewhere, warnings, shipped);
  ASSERT_TRUE(loaded.ok()) << loaded.error().to_string();
  World& lw = *loaded.value();
  EXPECT_TRUE(lw.registry().get<BudgetReport>(lw.entity(0)).from_cache);
  for (int k = 0; k < 3; ++k) EXPECT_EQ(lw.level_info(0, k)->modes, w->level_info(0, k)->modes) << "level " << k;
  EXPECT_TRUE(fs::is_empty(elsewhere.bake_dir)) << "loading from memory writes nothing";
}

TEST(DetailLevels, AFinerLevelIsExactACoarserOneWaitsForItsModesToCalm) {
  SceneDesc scene = bar_scene(false);
  scene.settings.gravity = Vec3::Zero();  // all the elastic energy is the vibration's
  const Vec3 g = Vec3::Zero();
  auto w = build(scene);
  ASSERT_TRUE(w);
  for (int k = 0; k < 3; ++k) {
    const LevelInfo li = w->level_info(0, k).value();
    std::printf("no gravity: level %d modes [%d %d %d]\n", k, li.modes[0], li.modes[1], li.modes[2]);
  }
  ASSERT_TRUE(w->set_level(0, 2).value());  // at rest: nothing to drop, it applies now
  const int tip = tip_vertex(*w);
  ASSERT_TRUE(w->apply_vertex_impulse(0, tip, Vec3(0.0, 0.2, 0.1)).ok());
  for (int s = 0; s < 10; ++s) ASSERT_FALSE(w->step().failed());

  // Finer: the coarse span lies in the fine one, so nothing moves and no energy changes.
  const Mat3X x = w->positions(0), v = w->velocities(0);
  const double e0 = energy(*w, g);
  ASSERT_TRUE(w->set_level(0, 0).value());
  EXPECT_EQ(w->level(0), 0);
  EXPECT_LT((w->positions(0) - x).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((w->velocities(0) - v).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_NEAR(energy(*w, g), e0, 1e-9 * std::abs(e0));
  EXPECT_GT(e0, 0.0);

  // A sharp tip impulse excites the fine modes: level 1 (level 2 here is rigid: it would drop
  // every vibration) waits while they hold more than 1% of the elastic energy, and no step
  // fails meanwhile.
  for (int s = 0; s < 5; ++s) ASSERT_FALSE(w->step().failed());
  ASSERT_TRUE(w->apply_vertex_impulse(0, tip, Vec3(0.0, 0.3, 0.2)).ok());
  ASSERT_FALSE(w->step().failed());
  EXPECT_FALSE(w->set_level(0, 1).value()) << "a sharp impulse put no energy in the dropped modes";
  EXPECT_EQ(w->requested_level(0), 1);
  EXPECT_EQ(w->level(0), 0);
  // Step until it applies (the stiffness damping calms the fine modes first). Before each
  // step, the criterion the step start applies; when it passes, the switch is made here (the
  // same decision the step would make) to measure the exact energy on both sides of it.
  const DetailLevels& dl = w->registry().get<DetailLevels>(w->entity(0));
  double before = 0.0, after = 0.0, motion_before = 0.0;
  int waited = 0;
  for (; waited < 600; ++waited) {
    const LevelSwitchEnergy e = level_switch_energy(w->registry(), w->entity(0), 1, g);
    if (e.jump <= dl.defer_share * e.motion || e.jump <= dl.rest_floor) {
      before = energy(*w, g);  // no gravity: elastic + kinetic
      motion_before = before;
      ASSERT_TRUE(w->set_level(0, 1).value());
      after = energy(*w, g);
      break;
    }
    ASSERT_FALSE(w->step().failed());
    ASSERT_EQ(w->level(0), 0) << "the step applied a switch the criterion refused";
  }
  ASSERT_EQ(w->level(0), 1) << "the request never applied in " << waited << " steps";
  EXPECT_GT(waited, 1);
  EXPECT_EQ(w->stats().deferred_level_steps, waited);
  EXPECT_EQ(w->requested_level(0), -1);
  std::printf("coarser switch after %d steps: energy %.6e -> %.6e J, jump %.3f%% (the rest floor %.2e J)\n", waited, before,
              after, 100.0 * (after - before) / motion_before, dl.rest_floor);
  EXPECT_GT(motion_before, 100.0 * dl.rest_floor) << "it waited until the body was at rest";
  // Within 1% of the body's elastic and kinetic energy, measured from the reconstructed state.
  EXPECT_LE(std::abs(after - before), 0.01 * motion_before);
  for (int s = 0; s < 30; ++s) ASSERT_FALSE(w->step().failed());
  EXPECT_FALSE(w->set_level(0, 3).ok());
  EXPECT_FALSE(w->set_level(0, -1).ok());
}

TEST(DetailLevels, UnderALoadTheCoarserLevelCannotCarryItWaitsUnlessItsShareAllows) {
  SceneDesc scene = bar_scene(false);
  const Vec3 g = scene.settings.gravity;
  auto w = build(scene);
  ASSERT_TRUE(w);
  for (int s = 0; s < 120; ++s) ASSERT_FALSE(w->step().failed());  // sagging, nearly settled
  // Level 2's modes cannot carry this sag within 1% of its elastic energy: the request waits,
  // and asking for the current level cancels it.
  EXPECT_FALSE(w->set_level(0, 2).value());
  for (int s = 0; s < 20; ++s) ASSERT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 0);
  EXPECT_EQ(w->requested_level(0), 2);
  EXPECT_TRUE(w->set_level(0, 0).value());
  EXPECT_EQ(w->requested_level(0), -1);

  // With a larger share it goes, and the exact energy changes by what the check evaluated for
  // that state (the switch applies the very mapping it judged, frames' shift included).
  SceneDesc loose = scene;
  loose.bodies[0].budget.level_energy_share = 10.0;
  auto l = build(loose);
  ASSERT_TRUE(l);
  ASSERT_TRUE(l->restore(w->state()).ok());
  ASSERT_FALSE(l->step().failed());  // the estimate reads the last step's K̃
  const double held = level_switch_energy(l->registry(), l->entity(0), 2, g).jump;
  const double before = energy(*l, g), elastic_before = elastic(*l);
  ASSERT_TRUE(l->set_level(0, 2).value());
  const double jump = energy(*l, g) - before;  // away from an equilibrium: the energy rises
  std::printf("sag: level 0 -> 2 would change the energy by %.4e J = %.1f%% of the elastic energy %.4e J; exact jump %.4e J\n",
              held, 100.0 * held / elastic_before, elastic_before, jump);
  EXPECT_GT(held, 0.01 * elastic_before);
  EXPECT_NEAR(std::abs(jump), held, 1e-9 * std::abs(before));
  for (int s = 0; s < 30; ++s) ASSERT_FALSE(l->step().failed());
}

TEST(DetailLevels, LevelChangesReplayBitForBit) {
  SceneDesc scene = bar_scene(false);
  scene.bodies[0].budget.level_energy_share = 1.0;  // every switch at once: this tests the record, not the wait
  scene.events.push_back({0.1, SceneEventAction::Level, "bar", Vec3::Zero(), Vec3::UnitX(), 0.0, 2});
  scene.events.push_back({0.3, SceneEventAction::Level, "bar", Vec3::Zero(), Vec3::UnitX(), 0.0, 0});
  scene.events.push_back({0.5, SceneEventAction::Level, "bar", Vec3::Zero(), Vec3::UnitX(), 0.0, 1});
  auto w = build(scene);
  ASSERT_TRUE(w);
  const std::string file = scene.bake_dir + "/levels.qrp";
  auto writer = ReplayWriter::open(file, make_replay_header(*w));
  ASSERT_TRUE(writer.ok()) << writer.error().to_string();
  ASSERT_TRUE(writer->append(w->state()).ok());
  std::vector<int> levels;
  for (int s = 0; s < 45; ++s) {
    ASSERT_FALSE(w->step().failed());
    ASSERT_TRUE(writer->append(w->state()).ok());
    levels.push_back(w->level(0));
  }
  ASSERT_TRUE(writer->close().ok());
  // All three levels were visited (the coarser ones may wait a step or two).
  for (int k : {0, 1, 2}) EXPECT_NE(std::find(levels.begin(), levels.end(), k), levels.end()) << k;
  EXPECT_EQ(levels.back(), 1);

  auto replay = read_replay(file);
  ASSERT_TRUE(replay.ok()) << replay.error().to_string();
  ASSERT_EQ(replay->header.bodies[0].level_modes.size(), 3u);
  // The world a replay is loaded into (load_replay_world reads the scene file; this scene is
  // made in code): the same scene, and the header's layout must match it.
  auto again = World::create(scene, *std::make_unique<Warnings>());
  ASSERT_TRUE(again.ok()) << again.error().to_string();
  EXPECT_EQ(make_replay_header(*again.value()).bodies[0].level_modes, replay->header.bodies[0].level_modes);
  // Each frame restored and stepped gives the next one, bit for bit — across the level changes.
  std::size_t made = 0;
  for (std::size_t f = 0; f + 1 < replay->frames.size(); ++f) {
    ASSERT_TRUE(restore_replay_frame(*again.value(), *replay, f, made).ok()) << f;
    EXPECT_EQ(again.value()->level(0), replay->frames[f].bodies[0].level);
    ASSERT_FALSE(again.value()->step().failed());
    const WorldState s = again.value()->state();
    const WorldState& want = replay->frames[f + 1];
    ASSERT_EQ(s.bodies[0].level, want.bodies[0].level) << "frame " << f + 1;
    for (std::size_t d = 0; d < s.bodies[0].domains.size(); ++d) {
      EXPECT_EQ(s.bodies[0].domains[d].q, want.bodies[0].domains[d].q) << "frame " << f + 1 << " domain " << d;
      EXPECT_EQ(s.bodies[0].domains[d].c, want.bodies[0].domains[d].c) << "frame " << f + 1 << " domain " << d;
    }
  }
  // A state that names a level the body lacks changes nothing.
  WorldState forged = w->state();
  forged.bodies[0].level = 7;
  const int level = w->level(0);
  EXPECT_FALSE(w->restore(forged).ok());
  EXPECT_EQ(w->level(0), level);
}

TEST(DetailLevels, TheDistancePolicyPicksTheLevelWithHysteresis) {
  SceneDesc scene = bar_scene(false);
  scene.settings.gravity = Vec3::Zero();  // at rest: every switch applies at once
  scene.bodies[0].budget.level_distances = {2.0, 5.0};
  auto w = build(scene);
  ASSERT_TRUE(w);
  const Mat3X rest = w->positions(0);
  const Vec3 centre = rest.rowwise().mean();  // near the mass centre of the uniform bar
  auto at = [&](double d) { return Vec3(centre + Vec3(0.0, d, 0.0)); };
  EXPECT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 0);  // no detail point: the policy is off
  w->set_detail_point(at(10.0));
  EXPECT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 2);
  w->set_detail_point(at(4.8));  // inside level 1's band, but not 10% inside level 2's edge
  EXPECT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 2);
  w->set_detail_point(at(4.0));
  EXPECT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 1);
  w->set_detail_point(at(2.1));  // past level 1's near edge by less than 10%: stays
  EXPECT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 1);
  w->set_detail_point(at(0.5));
  EXPECT_FALSE(w->step().failed());
  EXPECT_EQ(w->level(0), 0);
  w->clear_detail_point();
  ASSERT_TRUE(w->set_level(0, 1).ok());
  for (int s = 0; s < 5; ++s) EXPECT_FALSE(w->step().failed());
  EXPECT_GE(w->stats().level_switches, 4);
}

TEST(DetailLevels, SceneKeysAreCheckedByName) {
  const std::string dir = test::scratch_dir("levels_keys");
  auto refused = [&](const std::string& budget, const std::string& events, const std::string& key, const std::string& words) {
    const std::string text = "[simulation]\ndt = 0.01\n[[body]]\nname = \"bar\"\nmethod = \"multidomain\"\n"
                             "mesh = { box = [1, 0.1, 0.1], cells = [8, 2, 2] }\n"
                             "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.5]]\n[body.budget]\n" +
                             budget + "\n" + events;
    std::ofstream(dir + "/s.toml") << text;
    auto s = load_scene(dir + "/s.toml");
    ASSERT_FALSE(s.ok()) << budget << " / " << events;
    EXPECT_EQ(s.error().key.substr(0, key.size()), key) << s.error().to_string();
    EXPECT_NE(s.error().message.find(words), std::string::npos) << s.error().to_string();
  };
  refused("levels = [0.01, 0.003]", "", "body.bar.budget.levels", "rise");
  refused("levels = [0.01]", "", "body.bar.budget.levels", "2 to 8");
  refused("error = 0.01\nlevels = [0.01, 0.03]", "", "body.bar.budget.levels", "not both");
  refused("levels = [0.01, 0.7]", "", "body.bar.budget.levels", "(0, 0.5)");
  refused("levels = [0.01, 0.03]\nlevel_distances = [1, 2]", "", "body.bar.budget.level_distances", "one distance fewer");
  refused("error = 0.01\nlevel_distances = [1]", "", "body.bar.budget.level_distances", "go with levels");
  refused("levels = [0.01, 0.03, 0.1]\nlevel_distances = [3, 2]", "", "body.bar.budget.level_distances", "rise");
  refused("levels = [0.01, 0.03]", "[[events]]\ntime = 0.1\naction = \"level\"\nbody = \"bar\"\nlevel = 2\n", "events",
          "levels 0 to 1");
  refused("error = 0.01", "[[events]]\ntime = 0.1\naction = \"level\"\nbody = \"bar\"\nlevel = 1\n", "events",
          "no detail levels");
  refused("levels = [0.01, 0.03]", "[[events]]\ntime = 0.1\naction = \"level\"\nbody = \"bar\"\n", "events", "level");
}

}  // namespace
}  // namespace quilt
