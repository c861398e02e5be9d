// `quilt bench stability --quick` and `quilt bench peer --steps 20`: exit codes, the CSV files
// with their columns, and plausible content (no assertion on timings beyond "finite").
// Together about 30 s on two shared cores.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "tests/support/bench_support.hpp"
#include "tests/support/process.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

using test::Csv;
using test::expect_columns;
using test::have_gnuplot;
using test::read_csv;
const auto& quote = test::shell_quote;

class BenchStabilityPeer : public test::BenchCommandTest {
 protected:
  BenchStabilityPeer() : BenchCommandTest("bench_stability_peer") {}
};

TEST_F(BenchStabilityPeer, StabilityQuickWritesMapSpinDeformationAndCondition) {
  const test::ProcResult r = quilt("bench stability --quick --out " + quote(out_));
  ASSERT_EQ(r.code, expected_code()) << r.err << r.out;
  EXPECT_NE(r.out.find("total run time"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1e8-1e9"), std::string::npos) << "the printout compares with the paper";

  // a. the map: 5 methods × 3 h × 3 E, each cell stable or with a failing time.
  const Csv map = read_csv(out_ + "/stability_map.csv");
  expect_columns(map, {"method", "h", "E", "stable", "fail_time", "max_tip_displacement"}, "stability_map.csv");
  EXPECT_EQ(map.rows.size(), 45u);
  std::map<std::string, int> per_method;
  int unstable = 0;
  bool full_small_h_moderate_E = false;
  for (std::size_t i = 0; i < map.rows.size(); ++i) {
    ++per_method[map.text(i, "method")];
    const double stable = map.number(i, "stable");
    ASSERT_TRUE(stable == 0.0 || stable == 1.0) << "row " << i;
    EXPECT_TRUE(std::isfinite(map.number(i, "max_tip_displacement"))) << "row " << i;
    EXPECT_GE(map.number(i, "max_tip_displacement"), 0.0) << "row " << i;
    if (stable == 0.0) {
      ++unstable;
      EXPECT_GT(map.number(i, "fail_time"), 0.0) << "an unstable cell records when it failed, row " << i;
    } else {
      EXPECT_TRUE(map.text(i, "fail_time").empty()) << "row " << i;
    }
    if (map.text(i, "method") == "full" && std::abs(map.number(i, "h") - 1.0 / 360) < 1e-9 &&
        map.number(i, "E") == 1e6) {
      full_small_h_moderate_E = true;
      EXPECT_EQ(stable, 1.0) << "full space at h = 1/360, E = 1e6 is stable";
      EXPECT_GT(map.number(i, "max_tip_displacement"), 1e-3) << "the beam sags under gravity";
    }
  }
  EXPECT_TRUE(full_small_h_moderate_E);
  for (const char* m : {"full", "subspace", "multidomain", "twostep", "springs"}) EXPECT_EQ(per_method[m], 9) << m;
  if (unstable == 0) std::printf("note: no cell of the quick stability map is unstable\n");
  else std::printf("note: %d of %zu quick map cells unstable\n", unstable, map.rows.size());

  // b. spin: a reference row per omega with its angular momentum mostly kept, variants compared.
  const Csv spin = read_csv(out_ + "/spin.csv");
  expect_columns(spin, {"variant", "omega", "failed", "fail_time", "rms_length_error", "max_length_error",
                        "rms_tip_error", "final_length", "L_ratio"},
                 "spin.csv");
  int references = 0, paper_rows = 0;
  for (std::size_t i = 0; i < spin.rows.size(); ++i) {
    const std::string& v = spin.text(i, "variant");
    if (v.find("reference") != std::string::npos) {
      ++references;
      EXPECT_EQ(spin.number(i, "failed"), 0.0);
      EXPECT_GT(spin.number(i, "L_ratio"), 0.2) << "omega " << spin.number(i, "omega");
      EXPECT_LT(spin.number(i, "L_ratio"), 1.05) << "backward Euler does not create angular momentum";
      EXPECT_NEAR(spin.number(i, "final_length"), 1.0, 0.2);
    }
    if (v.find("paper") != std::string::npos && spin.number(i, "failed") == 0.0) {
      ++paper_rows;
      EXPECT_TRUE(std::isfinite(spin.number(i, "rms_length_error")));
      EXPECT_LT(spin.number(i, "rms_length_error"), 0.5);
    }
  }
  EXPECT_EQ(references, 3);
  EXPECT_GE(paper_rows, 1);

  // c. large deformation: every method, both scenarios, both materials.
  const Csv def = read_csv(out_ + "/large_deformation.csv");
  expect_columns(def, {"method", "scenario", "material", "failed", "fail_time", "recovered"}, "large_deformation.csv");
  EXPECT_EQ(def.rows.size(), 20u);
  for (std::size_t i = 0; i < def.rows.size(); ++i) {
    if (def.text(i, "method") == "full" && def.text(i, "material") == "neohookean") {
      EXPECT_EQ(def.number(i, "failed"), 0.0) << "full space Neo-Hookean survives " << def.text(i, "scenario");
    }
  }

  // d. condition numbers of an SPD matrix: finite, at least 1, the decoupled blocks better.
  const Csv cond = read_csv(out_ + "/condition.csv");
  expect_columns(cond, {"E", "step", "time", "cond_A", "lambda_min", "lambda_max"}, "condition.csv");
  ASSERT_GE(cond.rows.size(), 5u);
  for (std::size_t i = 0; i < cond.rows.size(); ++i) {
    EXPECT_GT(cond.number(i, "lambda_min"), 0.0) << "A is positive definite, row " << i;
    EXPECT_GE(cond.number(i, "cond_A"), 1.0);
    EXPECT_TRUE(std::isfinite(cond.number(i, "cond_A")));
    EXPECT_LE(cond.number(i, "cond_deformation_block"), cond.number(i, "cond_A") * (1 + 1e-9));
  }
  if (have_gnuplot()) {
    for (const char* png : {"stability_map.png", "spin.png", "condition.png"}) {
      EXPECT_GT(fs::file_size(fs::path(out_) / png), 1000u) << png;
    }
  }
  for (const auto& e : fs::directory_iterator(out_))
    EXPECT_EQ(e.path().string().find(".tmp"), std::string::npos) << "leftover " << e.path();
}

TEST_F(BenchStabilityPeer, PeerShortRunHasComparableRows) {
  const test::ProcResult r = quilt("bench peer --steps 20 --out " + quote(out_));
  ASSERT_EQ(r.code, expected_code()) << r.err << r.out;
  EXPECT_NE(r.out.find("total run time"), std::string::npos);
  const Csv peer = read_csv(out_ + "/peer.csv");
  expect_columns(peer, {"method", "config", "ms_per_step", "rms_error_over_diagonal", "peak_tip"}, "peer.csv");
  ASSERT_GE(peer.rows.size(), 5u);
  bool reference = false, multidomain = false, bullet_fem = false, bullet_links = false;
  for (std::size_t i = 0; i < peer.rows.size(); ++i) {
    const std::string& m = peer.text(i, "method");
    const double ms = peer.number(i, "ms_per_step");
    EXPECT_TRUE(std::isfinite(ms) && ms > 0.0) << m << " " << peer.text(i, "config") << ": ms " << ms;
    if (m == "quilt full") {
      reference = true;
      EXPECT_EQ(peer.number(i, "rms_error_over_diagonal"), 0.0);
      EXPECT_GT(peer.number(i, "peak_tip"), 0.05) << "the soft beam falls under gravity";
    }
    if (m == "quilt multidomain") {
      multidomain = true;
      EXPECT_LT(peer.number(i, "rms_error_over_diagonal"), 0.05);
    }
    if (m.rfind("bullet deformable", 0) == 0) bullet_fem = true;
    if (m.rfind("bullet softbody", 0) == 0) bullet_links = true;
  }
  EXPECT_TRUE(reference && multidomain && bullet_fem && bullet_links);
  // Bullet's Neo-Hookean in its Newton mode with projection solves the same backward Euler problem.
  int same_problem = 0;
  for (std::size_t i = 0; i < peer.rows.size(); ++i) {
    if (peer.text(i, "method") == "bullet deformable neohookean" && peer.text(i, "config") == "Newton <= 5 it; projection") {
      ++same_problem;
      EXPECT_LT(peer.number(i, "rms_error_over_diagonal"), 1e-3);
    }
  }
  EXPECT_EQ(same_problem, 1);
  if (have_gnuplot()) {
    EXPECT_GT(fs::file_size(fs::path(out_) / "peer.png"), 1000u);
  }
}

TEST_F(BenchStabilityPeer, BadOptionsExit2) {
  EXPECT_EQ(quilt("bench peer --steps abc --out " + quote(out_)).code, 2);
  EXPECT_EQ(quilt("bench peer --steps 0 --out " + quote(out_)).code, 2);
  EXPECT_EQ(quilt("bench peer --youngs=-5 --out " + quote(out_)).code, 2);
  const test::ProcResult no_out = quilt("bench stability --quick");
  EXPECT_EQ(no_out.code, 2);
  EXPECT_NE(no_out.err.find("--out"), std::string::npos) << no_out.err;
  const test::ProcResult extra = quilt("bench stability --quick --out " + quote(out_) + " --fast");
  EXPECT_EQ(extra.code, 2);
  EXPECT_NE(extra.err.find("--fast"), std::string::npos) << extra.err;
  EXPECT_FALSE(fs::exists(out_)) << "nothing is written on bad options";
}

}  // namespace
}  // namespace quilt
