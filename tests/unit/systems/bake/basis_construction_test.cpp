// Per-domain bases: invariants, agreement with whole-body modal analysis, modal derivatives
// against finite differences of the forces, sandwich identities, and the bake cache.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>

#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/fem/modal_analysis.hpp"
#include "quilt/engine/io/bake_cache.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "systems/bake/basis_construction.hpp"
#include "systems/bake/body_bake.hpp"
#include "systems/bake/partition.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

Material material() {
  Material m;
  m.youngs_modulus = 1e6;
  m.poisson_ratio = 0.3;
  m.density = 1000.0;
  return m;
}

TetMesh beam3() {
  Warnings w;
  auto m = load_tet_mesh(QUILT_SOURCE_DIR "/assets/meshes/beam3_tet/beam3_tet.veg", w);
  EXPECT_TRUE(m.ok());
  return m.value();
}

std::vector<char> pins_below(const TetMesh& mesh, int axis, double value) {
  std::vector<char> p(mesh.vertex_count(), 0);
  for (int k = 0; k < mesh.vertex_count(); ++k) p[k] = mesh.rest_positions(axis, k) <= value ? 1 : 0;
  return p;
}

void check_invariants(const TetMesh& mesh, const VecX& mass, const PartitionData& part,
                      const std::vector<DomainBasis>& bases, const char* what) {
  for (int d = 0; d < part.domain_count(); ++d) {
    const DomainInfo& dom = part.domains[d];
    const MatX& U = bases[d].basis->U;
    const int nd = static_cast<int>(dom.vertices.size());
    VecX m3(3 * nd);
    for (int k = 0; k < nd; ++k) m3.segment<3>(3 * k).setConstant(mass[dom.vertices[k]]);
    const MatX UtMU = U.transpose() * m3.asDiagonal() * U;
    EXPECT_LT((UtMU - MatX::Identity(U.cols(), U.cols())).norm(), 1e-8) << what << " domain " << d;
    if (dom.anchored) continue;
    MatX lin = MatX::Zero(3, U.cols()), ang = MatX::Zero(3, U.cols());
    double scale_lin = 0, scale_ang = 0;
    for (int k = 0; k < nd; ++k) {
      const double mk = mass[dom.vertices[k]];
      const Vec3 xh = mesh.rest_positions.col(dom.vertices[k]) - dom.rest_com;
      lin += mk * U.middleRows<3>(3 * k);
      ang += mk * skew(xh) * U.middleRows<3>(3 * k);
      scale_lin += mk * U.middleRows<3>(3 * k).norm();
      scale_ang += mk * xh.norm() * U.middleRows<3>(3 * k).norm();
    }
    EXPECT_LT(lin.norm(), 1e-8 * scale_lin) << what << " domain " << d;
    EXPECT_LT(ang.norm(), 1e-8 * scale_ang) << what << " domain " << d;
  }
}

struct Baked {
  TetMesh mesh;
  VecX mass;
  PartitionData part;
  std::vector<DomainBasis> bases;
};

Baked bake(TetMesh mesh, const std::vector<char>& pins, PartitionSettings ps, BasisSettings bs) {
  Baked b;
  b.mesh = std::move(mesh);
  b.mass = compute_lumped_masses(b.mesh, 1000.0);
  Warnings w;
  auto part = compute_partition(b.mesh, b.mass, pins, ps, w);
  EXPECT_TRUE(part.ok()) << (part.ok() ? "" : part.error().to_string());
  b.part = part.value();
  auto bases = build_domain_bases(b.mesh, material(), b.mass, pins, b.part, bs, w);
  EXPECT_TRUE(bases.ok()) << (bases.ok() ? "" : bases.error().to_string());
  b.bases = bases.value();
  return b;
}

TEST(BasisConstruction, InvariantsHoldForEveryMethodOnBeam3) {
  PartitionSettings ps;
  ps.method = PartitionMethod::Metis;
  ps.count = 3;
  for (bool pinned : {false, true})
    for (auto [method, region, name] :
         {std::tuple{BasisMethod::InterfaceAware, BasisRegion::Whole, "interface_aware"},
          std::tuple{BasisMethod::InterfaceAware, BasisRegion::Neighbours, "neighbours"},
          std::tuple{BasisMethod::FreeInterface, BasisRegion::Whole, "free_interface"},
          std::tuple{BasisMethod::Linear, BasisRegion::Whole, "linear"}}) {
      BasisSettings bs;
      bs.method = method;
      bs.region = region;
      bs.modes = 8;
      bs.linear_modes = 6;
      TetMesh mesh = beam3();
      const auto pins = pinned ? pins_below(mesh, 1, 1e-6) : std::vector<char>{};
      Baked b = bake(mesh, pins, ps, bs);
      ASSERT_EQ(b.bases.size(), 3u);
      check_invariants(b.mesh, b.mass, b.part, b.bases, name);
      int anchored = 0;
      for (const auto& d : b.part.domains) anchored += d.anchored;
      EXPECT_EQ(anchored, pinned ? 1 : 0);
    }
}

TEST(BasisConstruction, InvariantsOnSharedArmadillo) {
  auto path = test::shared_mesh_path("armadillo_pbd_4k/armadillo_4k.node");
  if (!path) GTEST_SKIP() << "../shared/data/meshes/armadillo_pbd_4k not found";
  Warnings w;
  auto mesh = load_tet_mesh(*path, w);
  ASSERT_TRUE(mesh.ok());
  PartitionSettings ps;
  ps.method = PartitionMethod::Metis;
  ps.count = 4;
  BasisSettings bs;
  bs.modes = 10;
  bs.linear_modes = 8;
  Baked b = bake(mesh.value(), {}, ps, bs);
  check_invariants(b.mesh, b.mass, b.part, b.bases, "armadillo_4k");
}

// One free domain with linear modes only: the reduced frequencies are the whole-mesh ones.
TEST(BasisConstruction, SingleDomainLinearModesMatchModalAnalysis) {
  TetMesh mesh = make_box_tet_mesh(Vec3(0.6, 0.1, 0.15), 12, 2, 3);
  const VecX mass = compute_lumped_masses(mesh, 1000.0);
  Warnings w;
  auto modal = compute_modes(*make_fem_assembly(mesh, material()), mass, {}, 8, w);
  ASSERT_TRUE(modal.ok());
  BasisSettings bs;
  bs.method = BasisMethod::Linear;
  bs.modes = 8;
  bs.linear_modes = 8;
  Baked b = bake(mesh, {}, PartitionSettings{}, bs);
  const VecX f = b.bases[0].basis->frequencies_hz;
  const auto ref = modal->frequencies_hz();
  ASSERT_EQ(f.size(), 8);
  for (int i = 0; i < 8; ++i) EXPECT_NEAR(f[i] / ref[i], 1.0, 1e-6) << i;
}

// The spin responses (BasisSettings::spin_modes) are the static responses to the six loads
// m_k A x_k, A symmetric, projected off the rigid modes, all with one common scale: K y = s b_A.
// Checked against the stiffness and loads formed here, not the bake's factorization.
TEST(BasisConstruction, SpinResponsesSolveTheCentrifugalLoads) {
  TetMesh mesh = make_box_tet_mesh(Vec3(0.5, 0.1, 0.1), 8, 2, 2);
  const VecX mass = compute_lumped_masses(mesh, 1000.0);
  const std::vector<char> free(mesh.vertex_count(), 0);
  Warnings w;
  const int L = 3;
  auto plain = compute_mode_pool(mesh, material(), mass, free, L, true, w);
  auto pool = compute_mode_pool(mesh, material(), mass, free, L, true, w, /*spin_responses=*/true);
  ASSERT_TRUE(pool.ok() && plain.ok());
  const int P = L + L * (L + 1) / 2;
  ASSERT_EQ(pool->Y.cols(), P + 6);
  EXPECT_TRUE((pool->Y.leftCols(P).array() == plain->Y.array()).all()) << "the other columns stay as they were";
  const auto fem = make_fem_assembly(mesh, material());
  VecX f0;
  SparseMat K = fem->pattern;
  compute_forces_and_stiffness(*fem, fem->rest_x, f0, K, false);
  const int n = mesh.vertex_count();
  const VecX m3 = mass.replicate(1, 3).transpose().reshaped();
  const Vec3 com = (mesh.rest_positions * mass) / mass.sum();
  MatX R = MatX::Zero(3 * n, 6);
  for (int k = 0; k < n; ++k)
    for (int a = 0; a < 3; ++a) {
      R(3 * k + a, a) = 1;
      R.block<3, 1>(3 * k, 3 + a) = Vec3::Unit(a).cross(mesh.rest_positions.col(k) - com);
    }
  const MatX MR = m3.asDiagonal() * R;
  double scale = 0.0, largest = 0.0;
  int col = P;
  for (int a = 0; a < 3; ++a)
    for (int b = a; b < 3; ++b, ++col) {
      Mat3 A = Mat3::Zero();
      A(a, b) = A(b, a) = 1.0;
      VecX load(3 * n);
      for (int k = 0; k < n; ++k) load.segment<3>(3 * k) = mass[k] * (A * mesh.rest_positions.col(k));
      load -= MR * (R.transpose() * MR).ldlt().solve(R.transpose() * load);
      const VecX y = pool->Y.col(col);
      const VecX Ky = K * y;
      if (col == P) scale = Ky.dot(load) / load.squaredNorm();
      EXPECT_LT((Ky - scale * load).norm(), 1e-6 * scale * load.norm()) << "A(" << a << "," << b << ")";
      EXPECT_LT((MR.transpose() * y).norm(), 1e-8 * std::sqrt(y.dot(m3.cwiseProduct(y))) * std::sqrt(mass.sum()));
      largest = std::max(largest, std::sqrt(y.dot(m3.cwiseProduct(y))));
    }
  EXPECT_NEAR(largest, 1.0, 1e-12) << "the largest has the M-norm of the first linear mode";
  // A pinned body gets none (its spin about the pins has a uniform load part they lack).
  BasisSettings bs;
  EXPECT_TRUE(spin_modes_apply(bs, free));
  EXPECT_FALSE(spin_modes_apply(bs, pins_below(mesh, 0, 1e-9)));
  bs.method = BasisMethod::Linear;
  EXPECT_FALSE(spin_modes_apply(bs, free));
}

// K Φ_ij = ∂²f/∂ψ_i∂ψ_j (since K = −∂f/∂x and Φ_ij = −K⁻¹ (∂K/∂ψ_i) ψ_j), with the right side
// from a four-point difference of the forces — independent of the stiffness differences the
// bake uses.
TEST(BasisConstruction, ModalDerivativesMatchForceDifferences) {
  for (bool pinned : {true, false}) {
    TetMesh mesh = make_box_tet_mesh(Vec3(0.5, 0.1, 0.1), 8, 2, 2);
    const VecX mass = compute_lumped_masses(mesh, 1000.0);
    const auto pins = pinned ? pins_below(mesh, 0, 1e-9) : std::vector<char>(mesh.vertex_count(), 0);
    Warnings w;
    const int L = 3;
    auto pool = compute_mode_pool(mesh, material(), mass, pins, L, true, w);
    ASSERT_TRUE(pool.ok()) << pool.error().to_string();
    const auto fem = make_fem_assembly(mesh, material());
    VecX f0;
    SparseMat K = fem->pattern;
    compute_forces_and_stiffness(*fem, fem->rest_x, f0, K, false);
    const VecX m3 = mass.replicate(1, 3).transpose().reshaped();
    int col = L;
    const VecX& lam = pool->eigenvalues;
    for (int i = 0; i < L; ++i)
      for (int j = i; j < L; ++j, ++col) {
        const VecX phi = pool->Y.col(col) * (lam[i] * lam[j] / (lam[0] * lam[0]));
        const VecX& pi = pool->linear_modes.col(i);
        const VecX& pj = pool->linear_modes.col(j);
        const double h = 1e-4 / std::max(pi.cwiseAbs().maxCoeff(), pj.cwiseAbs().maxCoeff());
        VecX fpp, fpm, fmp, fmm;
        compute_elastic_forces(*fem, fem->rest_x + h * pi + h * pj, fpp);
        compute_elastic_forces(*fem, fem->rest_x + h * pi - h * pj, fpm);
        compute_elastic_forces(*fem, fem->rest_x - h * pi + h * pj, fmp);
        compute_elastic_forces(*fem, fem->rest_x - h * pi - h * pj, fmm);
        VecX d2f = (fpp - fpm - fmp + fmm) / (4 * h * h);
        VecX lhs = K * phi;
        for (int k = 0; k < mesh.vertex_count(); ++k)
          if (pins[k]) d2f.segment<3>(3 * k).setZero(), lhs.segment<3>(3 * k).setZero();
        if (!pinned) {
          // Free body: Φ solves the equation projected off the rigid null space, and is itself
          // M-orthogonal to the rigid modes. Compare the parts orthogonal to rigid motions.
          MatX R = MatX::Zero(3 * mesh.vertex_count(), 6);
          const Vec3 com = (mesh.rest_positions * mass) / mass.sum();
          for (int k = 0; k < mesh.vertex_count(); ++k)
            for (int a = 0; a < 3; ++a) {
              R(3 * k + a, a) = 1;
              R.block<3, 1>(3 * k, 3 + a) = Vec3::Unit(a).cross(mesh.rest_positions.col(k) - com);
            }
          // Project d2f onto range(K) = {b : Rᵀb = 0} along M R (as the bake does).
          const MatX MR = m3.asDiagonal() * R;
          d2f -= MR * (R.transpose() * MR).ldlt().solve(R.transpose() * d2f);
          EXPECT_LT((R.transpose() * m3.asDiagonal() * phi).norm(), 1e-8 * phi.norm() * std::sqrt(mass.sum()));
        }
        EXPECT_LT((lhs - d2f).norm(), 2e-3 * d2f.norm()) << (pinned ? "pinned" : "free") << " i=" << i << " j=" << j;
      }
  }
}

TEST(SandwichTerms, IdentitiesAgainstPerVertexSums) {
  BasisSettings bs;
  bs.modes = 6;
  bs.linear_modes = 4;
  PartitionSettings ps;
  ps.method = PartitionMethod::Planes;
  ps.planes.push_back(Eigen::Vector4d(1, 0, 0, 0.25));
  Baked b = bake(make_box_tet_mesh(Vec3(0.5, 0.1, 0.1), 8, 2, 2), {}, ps, bs);
  std::mt19937 rng(3);
  std::normal_distribution<double> g;
  for (int d = 0; d < b.part.domain_count(); ++d) {
    const SandwichData& sw = *b.bases[d].sandwich;
    const MatX& U = b.bases[d].basis->U;
    const int r = static_cast<int>(U.cols());
    const DomainInfo& dom = b.part.domains[d];
    const double scale = sw.S[0].norm() + sw.S[1].norm() + sw.S[2].norm();
    for (int a = 0; a < 3; ++a) {
      EXPECT_LT((sw.S[a] + sw.S[a].transpose()).norm(), 1e-12 * scale);   // antisymmetric
      EXPECT_LT(sw.s[a].norm(), 1e-8 * scale);                          // free domain
      for (int c = 0; c < 3; ++c) EXPECT_LT((sw.T[a][c] - sw.T[c][a].transpose()).norm(), 1e-12 * scale);
    }
    const Vec3 w(g(rng), g(rng), g(rng));
    VecX qd(r), q(r);
    for (int i = 0; i < r; ++i) qd[i] = g(rng), q[i] = g(rng);
    VecX cor = VecX::Zero(r), cen = VecX::Zero(r), cen_ref = VecX::Zero(r), cor_ref = VecX::Zero(r);
    for (int a = 0; a < 3; ++a) {
      cor += w[a] * sw.S[a] * qd;
      for (int c = 0; c < 3; ++c) cen += w[a] * w[c] * (sw.t[a][c] + sw.T[a][c] * q);
    }
    for (std::size_t k = 0; k < dom.vertices.size(); ++k) {
      const double m = b.mass[dom.vertices[k]];
      const auto Uk = U.middleRows<3>(3 * k);
      const Vec3 xh = b.mesh.rest_positions.col(dom.vertices[k]) - dom.rest_com;
      cor_ref += m * Uk.transpose() * w.cross(Uk * qd);
      cen_ref += m * Uk.transpose() * w.cross(w.cross(xh + Uk * q));
    }
    EXPECT_LT((cor - cor_ref).norm(), 1e-10 * cor_ref.norm());
    EXPECT_LT((cen - cen_ref).norm(), 1e-10 * cen_ref.norm());
  }
}

TEST(BakeCache, RoundTripStaleAndCorruptFiles) {
  const std::string dir = test::scratch_dir("bake_cache");
  const std::string path = dir + "/beam.qbake";
  std::filesystem::remove(path);
  TetMesh mesh = make_box_tet_mesh(Vec3(0.5, 0.1, 0.1), 8, 2, 2);
  const VecX mass = compute_lumped_masses(mesh, 1000.0);
  BodyBakeSettings s;
  s.partition.method = PartitionMethod::Planes;
  s.partition.planes.push_back(Eigen::Vector4d(1, 0, 0, 0.25));
  s.basis.modes = 6;
  s.basis.linear_modes = 4;
  s.cache_path = path;
  Warnings w;
  auto first = bake_body(mesh, material(), mass, {}, s, w);
  ASSERT_TRUE(first.ok()) << first.error().to_string();
  EXPECT_FALSE(first->from_cache);
  auto second = bake_body(mesh, material(), mass, {}, s, w);
  ASSERT_TRUE(second.ok());
  EXPECT_TRUE(second->from_cache);
  for (int d = 0; d < 2; ++d) {
    EXPECT_EQ(first->domains[d].basis->U, second->domains[d].basis->U);
    EXPECT_EQ(first->domains[d].sandwich->T[0][1], second->domains[d].sandwich->T[0][1]);
  }
  // Changed material or mode count: stale, rebuilt with a message.
  Material soft = material();
  soft.youngs_modulus *= 2;
  auto third = bake_body(mesh, soft, mass, {}, s, w);
  ASSERT_TRUE(third.ok());
  EXPECT_FALSE(third->from_cache);
  EXPECT_NE(third->cache_note.find("stale"), std::string::npos) << third->cache_note;
  s.basis.modes = 5;
  auto fourth = bake_body(mesh, soft, mass, {}, s, w);
  ASSERT_TRUE(fourth.ok());
  EXPECT_FALSE(fourth->from_cache);
  EXPECT_EQ(fourth->domains[0].basis->U.cols(), 5);
  // Truncated and corrupted files are rejected, never trusted.
  const auto size = std::filesystem::file_size(path);
  std::filesystem::resize_file(path, size / 2);
  auto truncated = load_bake_cache(path, fourth->key);
  ASSERT_FALSE(truncated.ok());
  EXPECT_NE(truncated.error().message.find("truncated"), std::string::npos) << truncated.error().message;
  auto rebuilt = bake_body(mesh, soft, mass, {}, s, w);
  ASSERT_TRUE(rebuilt.ok());
  EXPECT_FALSE(rebuilt->from_cache);
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(100);
    f.put('\x7f');
  }
  auto corrupt = load_bake_cache(path, rebuilt->key);
  ASSERT_FALSE(corrupt.ok());
  EXPECT_NE(corrupt.error().message.find("corrupt"), std::string::npos);
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// region = "neighbours" must stay closer to the whole-body interface-aware basis than the
// free-interface basis does (DESIGN §2), by the M-weighted principal angles between subspaces.
// Measured on armadillo_4k in 4 domains, r = 10: mean cos² 0.53–0.69 for neighbours against
// 0.27–0.54 for free_interface (the trailing PCA modes differ most; trajectory error against
// full space is the real measure and belongs to the dynamics tests).
TEST(BasisConstruction, NeighboursRegionStaysCloseToWholeBody) {
  auto path = test::shared_mesh_path("armadillo_pbd_4k/armadillo_4k.node");
  if (!path) GTEST_SKIP() << "../shared/data/meshes/armadillo_pbd_4k not found";
  Warnings w;
  auto mesh = load_tet_mesh(*path, w);
  ASSERT_TRUE(mesh.ok());
  PartitionSettings ps;
  ps.method = PartitionMethod::Metis;
  ps.count = 4;
  BasisSettings bs;
  bs.modes = 10;
  bs.linear_modes = 10;
  Baked whole = bake(mesh.value(), {}, ps, bs);
  bs.region = BasisRegion::Neighbours;
  Baked neigh = bake(mesh.value(), {}, ps, bs);
  bs.region = BasisRegion::Whole;
  bs.method = BasisMethod::FreeInterface;
  Baked free = bake(mesh.value(), {}, ps, bs);
  auto mean_cos2 = [&](const Baked& a, const Baked& b, int d) {
    const DomainInfo& dom = a.part.domains[d];
    VecX m3(3 * dom.vertices.size());
    for (std::size_t k = 0; k < dom.vertices.size(); ++k) m3.segment<3>(3 * k).setConstant(a.mass[dom.vertices[k]]);
    const MatX C = a.bases[d].basis->U.transpose() * m3.asDiagonal() * b.bases[d].basis->U;
    const VecX c = Eigen::JacobiSVD<MatX>(C).singularValues();
    return c.squaredNorm() / c.size();
  };
  for (int d = 0; d < 4; ++d) {
    const double cn = mean_cos2(whole, neigh, d), cf = mean_cos2(whole, free, d);
    std::printf("domain %d: mean cos² of principal angles to the whole-body basis: neighbours %.4f, free_interface %.4f\n",
                d, cn, cf);
    EXPECT_GT(cn, cf);
  }
}

TEST(BasisConstruction, AReuseScopeBuildsTheWholeBodyPoolOnceForEveryPartition) {
  // The budget search bakes several partitions of one body; their bases start from the same
  // whole-body pool. Inside a WholeBodyPoolReuse the second partition takes the first's pool,
  // and its bases are the ones it would have built alone, bit for bit.
  const TetMesh mesh = beam3();
  const VecX mass = compute_lumped_masses(mesh, 1000.0);
  const std::vector<char> pins = pins_below(mesh, 0, mesh.rest_positions.row(0).minCoeff() + 1e-9);
  BasisSettings bs;
  bs.modes = 8;
  bs.linear_modes = 6;
  PartitionSettings three, one;
  three.method = PartitionMethod::Metis;
  three.count = 3;
  one.method = PartitionMethod::Single;
  Warnings w;
  const PartitionData part3 = compute_partition(mesh, mass, pins, three, w).value();
  const PartitionData part1 = compute_partition(mesh, mass, pins, one, w).value();
  auto alone = build_domain_bases(mesh, material(), mass, pins, part3, bs, w);
  ASSERT_TRUE(alone.ok());
  EXPECT_EQ(WholeBodyPoolReuse::current(), nullptr);
  {
    const WholeBodyPoolReuse scope;
    EXPECT_EQ(WholeBodyPoolReuse::current(), &scope);
    ASSERT_TRUE(build_domain_bases(mesh, material(), mass, pins, part1, bs, w).ok());
    EXPECT_EQ(scope.reused(), 0);
    auto again = build_domain_bases(mesh, material(), mass, pins, part3, bs, w);
    ASSERT_TRUE(again.ok());
    EXPECT_EQ(scope.reused(), 1);
    for (int d = 0; d < part3.domain_count(); ++d) {
      const MatX& a = alone.value()[d].basis->U;
      const MatX& b = again.value()[d].basis->U;
      ASSERT_EQ(a.rows(), b.rows());
      ASSERT_EQ(a.cols(), b.cols());
      EXPECT_EQ((a - b).cwiseAbs().maxCoeff(), 0.0) << "domain " << d;
    }
    // Another material, other pins or another pool size is another pool.
    Material stiffer = material();
    stiffer.youngs_modulus *= 2.0;
    ASSERT_TRUE(build_domain_bases(mesh, stiffer, mass, pins, part3, bs, w).ok());
    ASSERT_TRUE(build_domain_bases(mesh, material(), mass, std::vector<char>(mesh.vertex_count(), 0), part3, bs, w).ok());
    BasisSettings more = bs;
    more.linear_modes = 7;
    ASSERT_TRUE(build_domain_bases(mesh, material(), mass, pins, part3, more, w).ok());
    EXPECT_EQ(scope.reused(), 1);
  }
  EXPECT_EQ(WholeBodyPoolReuse::current(), nullptr);
}

}  // namespace
}  // namespace quilt
