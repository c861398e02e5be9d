// `quilt bench pareto --quick`, `bench tables` and `bench energy --quick` on the shipped paper
// beam: exit codes, the CSV columns, and physics the numbers must show whatever the machine —
// the full-space row is the zero of the error, the multidomain beam is within 1% of it, the
// two-step scheme is far off (the paper's artificial damping of the rigid motion), the Pareto
// front is non-dominated, one-step energy dissipation follows full-space backward Euler's.
// No assertion on timings beyond "finite and positive". About 40 s on two shared cores.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>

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

const std::string kBeam = QUILT_SOURCE_DIR "/assets/scenes/paper/beam.toml";

class BenchParetoTablesEnergy : public test::BenchCommandTest {
 protected:
  BenchParetoTablesEnergy() : BenchCommandTest("bench_pareto_tables_energy") {}
  void expect_no_leftovers() {
    for (const auto& e : fs::recursive_directory_iterator(out_))
      EXPECT_EQ(e.path().filename().string().find(".tmp"), std::string::npos) << "leftover " << e.path();
  }
};

TEST_F(BenchParetoTablesEnergy, ParetoQuickBeamHasEveryMethodAndANonDominatedFront) {
  const test::ProcResult r = quilt("bench pareto " + quote(kBeam) + " --quick --steps 30 --training-poses 10 --out " + quote(out_));
  ASSERT_EQ(r.code, expected_code()) << r.err << r.out;
  const Csv csv = read_csv(out_ + "/pareto.csv");
  expect_columns(csv, {"scene", "method", "cubature", "config", "modes", "samples", "spring_stiffness", "dofs",
                       "cubature_tets", "ms_per_step", "rms_error_over_diagonal", "max_error_over_diagonal"},
                 "pareto.csv");
  std::set<std::string> methods, cubatures;
  double multidomain_exact = NAN, twostep_exact = NAN;
  for (std::size_t i = 0; i < csv.rows.size(); ++i) {
    const std::string& m = csv.text(i, "method");
    methods.insert(m);
    cubatures.insert(csv.text(i, "cubature"));
    EXPECT_EQ(csv.text(i, "scene"), "beam");
    EXPECT_TRUE(csv.number(i, "ms_per_step") > 0.0) << "row " << i;
    const double e = csv.number(i, "rms_error_over_diagonal");
    if (m == "full") {
      EXPECT_EQ(e, 0.0) << "the reference row";
      EXPECT_EQ(csv.number(i, "dofs"), 3.0 * (525 - 25)) << "3 per free vertex of the 21 × 5 × 5 grid, 25 pinned";
      continue;
    }
    ASSERT_TRUE(std::isfinite(e) && e > 0.0) << csv.text(i, "config") << ": " << csv.text(i, "note");
    EXPECT_LE(e, csv.number(i, "max_error_over_diagonal") * (1 + 1e-12)) << "an RMS is at most the max";
    if (m == "multidomain" && csv.text(i, "cubature") == "exact" && csv.number(i, "modes") == 10)
      multidomain_exact = e;  // --quick sweeps r = 10 and 40
    if (m == "twostep" && csv.text(i, "cubature") == "exact") twostep_exact = e;
    // --quick has one auto point, an error budget of 1e-2 (the search's protocol is not this
    // run's: its choice must still hold here, within the 1.25 × target).
    if (m == "auto") {
      EXPECT_EQ(csv.text(i, "config").rfind("auto 0.01 [", 0), 0u) << csv.text(i, "config");
      EXPECT_LE(e, 1.25e-2) << csv.text(i, "config");
      EXPECT_NE(csv.number(i, "pareto"), 1.0) << "auto points are charted, not part of the swept front";
    }
  }
  EXPECT_EQ(methods, (std::set<std::string>{"full", "subspace", "multidomain", "springs", "twostep", "auto"}));
  EXPECT_EQ(cubatures, (std::set<std::string>{"exact", "domain", "uniform", "nonuniform"}));
  // The clamped beam's tip is within 0.6% of full space (multidomain_accuracy_test); over the
  // whole run and every vertex the RMS error stays well under 1% of the diagonal.
  EXPECT_LT(multidomain_exact, 1e-2);
  // The two-step scheme damps the free domain's rigid motion (paper §4.3): far worse.
  EXPECT_GT(twostep_exact, 10.0 * multidomain_exact);
  // The front: at least one row, and no row of it is beaten on both axes by any other row.
  int front = 0;
  for (std::size_t i = 0; i < csv.rows.size(); ++i) {
    if (csv.number(i, "pareto") != 1.0) continue;
    ++front;
    for (std::size_t j = 0; j < csv.rows.size(); ++j) {
      if (j == i || csv.text(j, "method") == "full" || csv.text(j, "method") == "auto") continue;
      const bool faster = csv.number(j, "ms_per_step") < csv.number(i, "ms_per_step");
      const bool better = csv.number(j, "rms_error_over_diagonal") < csv.number(i, "rms_error_over_diagonal");
      EXPECT_FALSE(faster && better) << csv.text(j, "config") << " dominates front row " << csv.text(i, "config");
    }
  }
  EXPECT_GE(front, 1);
  if (have_gnuplot()) {
    EXPECT_GT(fs::file_size(fs::path(out_) / "pareto.png"), 1000u);
    // --replot redraws the chart from the CSV alone.
    const std::string again = dir_ + "/replot";
    const test::ProcResult re = quilt("bench pareto --replot " + quote(out_ + "/pareto.csv") + " --out " + quote(again));
    EXPECT_EQ(re.code, 0) << re.err;
    EXPECT_GT(fs::file_size(fs::path(again) / "pareto.png"), 1000u);
  }
  expect_no_leftovers();
}

TEST_F(BenchParetoTablesEnergy, ParetoRefusesASceneWithoutDomainsAndABadPeerFile) {
  const test::ProcResult no_domains =
      quilt("bench pareto " + quote(QUILT_SOURCE_DIR "/assets/scenes/cantilever.toml") + " --out " + quote(out_));
  EXPECT_EQ(no_domains.code, 2);
  EXPECT_NE(no_domains.err.find("cantilever.toml"), std::string::npos) << no_domains.err;
  EXPECT_NE(no_domains.err.find("[body.domains]"), std::string::npos) << no_domains.err;
  const std::string bad_peer = dir_ + "/peer.csv";
  std::ofstream(bad_peer) << "method,config,ms_per_step,rms_error_over_diagonal\nbullet,x,fast,0.1\n";
  const test::ProcResult peer = quilt("bench pareto " + quote(kBeam) + " --peer " + quote(bad_peer) + " --out " + quote(out_));
  EXPECT_EQ(peer.code, 2);
  EXPECT_NE(peer.err.find("peer.csv:2:"), std::string::npos) << "names the file and line: " << peer.err;
  const std::string bad_csv = dir_ + "/pareto.csv";
  std::ofstream(bad_csv) << "scene,method,cubature,config,ms_per_step,rms_error_over_diagonal,pareto\nbeam,full\n";
  const test::ProcResult replot = quilt("bench pareto --replot " + quote(bad_csv) + " --out " + quote(out_));
  EXPECT_EQ(replot.code, 2);
  EXPECT_NE(replot.err.find("pareto.csv:2:"), std::string::npos) << replot.err;
  EXPECT_FALSE(fs::exists(out_)) << "nothing is written on bad input";
}

TEST_F(BenchParetoTablesEnergy, TablesBeamRowsHaveTheSameDofsAndStageTimes) {
  const test::ProcResult r = quilt("bench tables " + quote(kBeam) + " --modes 20 --steps 3 --out " + quote(out_));
  ASSERT_EQ(r.code, expected_code()) << r.err << r.out;
  const Csv t3 = read_csv(out_ + "/table3.csv");
  expect_columns(t3, {"scene", "method", "cubature", "modes", "dofs", "vertices", "tets", "domains", "interface_tets",
                      "interface_cubature_tets", "total_cubature_tets", "domain_dynamics_ms", "coupling_ms",
                      "factorization_ms", "reconstruction_ms", "other_ms", "total_ms"},
                 "table3.csv");
  ASSERT_EQ(t3.rows.size(), 1u);
  EXPECT_EQ(t3.number(0, "dofs"), 46.0) << "2 domains × 20 modes + 6 rigid DoFs of the free one";
  EXPECT_EQ(t3.number(0, "tets"), 1920.0);
  EXPECT_EQ(t3.number(0, "domains"), 2.0);
  EXPECT_GT(t3.number(0, "interface_tets"), 0.0);
  EXPECT_LE(t3.number(0, "interface_cubature_tets"), t3.number(0, "interface_tets"));
  EXPECT_LT(t3.number(0, "total_cubature_tets"), 1920.0) << "cubature evaluates fewer tets than the mesh has";
  EXPECT_GT(t3.number(0, "domain_dynamics_ms"), 0.0);
  EXPECT_LE(t3.number(0, "domain_dynamics_ms") + t3.number(0, "coupling_ms"), t3.number(0, "total_ms") * 1.5);
  const Csv t4 = read_csv(out_ + "/table4.csv");
  expect_columns(t4, {"scene", "modes_per_domain", "column", "method", "cubature", "dofs", "ms_per_step", "fps"},
                 "table4.csv");
  ASSERT_EQ(t4.rows.size(), 3u);
  std::map<std::string, double> dofs;
  for (std::size_t i = 0; i < t4.rows.size(); ++i) {
    dofs[t4.text(i, "column")] = t4.number(i, "dofs");
    EXPECT_NEAR(t4.number(i, "fps") * t4.number(i, "ms_per_step"), 1000.0, 0.01) << "fps = 1000 / ms (6 digits in the CSV)";
  }
  EXPECT_EQ(dofs["single domain"], dofs["ours"]) << "the clamped single domain has no rigid DoFs: r = 46";
  EXPECT_EQ(dofs["no interface cubature"], dofs["ours"]);
  EXPECT_NE(test::read_file(out_ + "/tables.md").find("| beam | 20 |"), std::string::npos);
  expect_no_leftovers();
}

TEST_F(BenchParetoTablesEnergy, EnergyQuickOneStepDissipatesLikeFullSpaceAndTwoStepSwingsBack) {
  const test::ProcResult r = quilt("bench energy --quick --out " + quote(out_));
  ASSERT_EQ(r.code, expected_code()) << r.err << r.out;
  const Csv sum = read_csv(out_ + "/energy_summary.csv");
  expect_columns(sum, {"method", "h", "steps", "start_energy_J", "final_over_start", "half_time_s",
                       "tip_amplitude_last_s_m", "ms_per_step"},
                 "energy_summary.csv");
  ASSERT_EQ(sum.rows.size(), 6u);
  std::map<std::string, std::map<int, std::size_t>> row;  // method → 1/h → row
  for (std::size_t i = 0; i < sum.rows.size(); ++i)
    row[sum.text(i, "method")][static_cast<int>(std::lround(1.0 / sum.number(i, "h")))] = i;
  for (int inv_h : {30, 120}) {
    ASSERT_TRUE(row["multidomain"].count(inv_h) && row["twostep"].count(inv_h) && row["full"].count(inv_h));
    const std::size_t md = row["multidomain"][inv_h], full = row["full"][inv_h], two = row["twostep"][inv_h];
    // Backward Euler is dissipative: nothing ends above its start.
    for (std::size_t i : {md, full, two}) {
      EXPECT_GT(sum.number(i, "final_over_start"), 0.0);
      EXPECT_LT(sum.number(i, "final_over_start"), 1.0);
    }
    // The same bent start in the two-domain subspace holds nearly the full energy (2.09 J).
    EXPECT_NEAR(sum.number(md, "start_energy_J"), sum.number(full, "start_energy_J"), 0.01 * sum.number(full, "start_energy_J"));
    // One-step follows the full-space integrator's dissipation.
    EXPECT_NEAR(sum.number(md, "final_over_start"), sum.number(full, "final_over_start"), 0.03) << "h = 1/" << inv_h;
  }
  // Backward Euler only dissipates: the one-step and full-space energies never rise. The
  // two-step sweep lags the rigid motion behind the deformation, and its energy swings back up
  // after falling (by 0.62 and 0.75 of the start at h = 1/120 and 1/30 when measured): an
  // artifact the coupled solve does not have. At h = 1/120 it also loses half its energy 4×
  // sooner (0.15 s against 0.58 s).
  const Csv curve = read_csv(out_ + "/energy.csv");
  expect_columns(curve, {"method", "h", "time", "energy_J", "relative", "tip_z_m"}, "energy.csv");
  std::map<std::string, double> low, rise;  // method/h → running minimum, largest rise above it
  for (std::size_t i = 0; i < curve.rows.size(); ++i) {
    const std::string key = curve.text(i, "method") + " 1/" + std::to_string(std::lround(1.0 / curve.number(i, "h")));
    const double e = curve.number(i, "relative");
    low[key] = low.count(key) ? std::min(low[key], e) : e;
    rise[key] = std::max(rise[key], e - low[key]);
  }
  ASSERT_EQ(rise.size(), 6u);
  for (const auto& [key, r] : rise) {
    if (key.rfind("twostep", 0) == 0) {
      EXPECT_GT(r, 0.2) << key;
    } else {
      EXPECT_LT(r, 1e-6) << key;
    }
  }
  EXPECT_LT(sum.number(row["twostep"][120], "half_time_s"), 0.5 * sum.number(row["multidomain"][120], "half_time_s"));
  if (have_gnuplot()) {
    EXPECT_GT(fs::file_size(fs::path(out_) / "energy.png"), 1000u);
  }
  expect_no_leftovers();
}

}  // namespace
}  // namespace quilt
