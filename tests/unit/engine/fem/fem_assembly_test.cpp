// The assembly order (fem_assembly.hpp): every tet once, no vertex shared by two ranges' tets
// (they run concurrently), no two tets of a colour sharing a vertex (the colours run after); and the assembled K and forces
// equal to a plain element-by-element sum, with the same bits at one and two threads.
#include <gtest/gtest.h>
#include <omp.h>

#include <random>
#include <set>
#include <vector>

#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"

namespace quilt {
namespace {

TEST(FemAssembly, RangesAndColoursCoverEveryTetOnceWithoutConflictsAndAssembleAtAnyThreadCount) {
  // Numbered at random, as mesh files may be: the order must not depend on the file's.
  TetMesh mesh = make_box_tet_mesh(Vec3(1.0, 0.3, 0.3), 40, 12, 12);
  std::mt19937 rng(7);
  std::vector<int> perm(mesh.vertex_count());
  for (int i = 0; i < mesh.vertex_count(); ++i) perm[i] = i;
  std::shuffle(perm.begin(), perm.end(), rng);
  Mat3X X(3, mesh.vertex_count());
  for (int i = 0; i < mesh.vertex_count(); ++i) X.col(perm[i]) = mesh.rest_positions.col(i);
  mesh.rest_positions = X;
  for (auto& t : mesh.tets)
    for (int& v : t) v = perm[v];
  std::shuffle(mesh.tets.begin(), mesh.tets.end(), rng);
  Material material;
  material.youngs_modulus = 1e6;
  auto fem = make_fem_assembly(mesh, material);
  const int m = mesh.tet_count(), n = mesh.vertex_count();
  ASSERT_GE(fem->ranges.size(), 2u) << m << " tets";

  std::vector<int> seen(m, 0), range_of_vertex(n, -1);
  std::size_t inside = 0;
  for (std::size_t k = 0; k < fem->ranges.size(); ++k)
    for (int t : fem->ranges[k]) {
      ++seen[t], ++inside;
      for (int v : mesh.tets[t]) {
        EXPECT_TRUE(range_of_vertex[v] < 0 || range_of_vertex[v] == static_cast<int>(k)) << "vertex " << v << " in two ranges";
        range_of_vertex[v] = static_cast<int>(k);
      }
    }
  for (const auto& colour : fem->colours) {
    std::set<int> vertices;
    for (int t : colour) {
      ++seen[t];
      for (int v : mesh.tets[t]) {
        EXPECT_TRUE(vertices.insert(v).second) << "two tets of a colour share vertex " << v;
      }
    }
  }
  for (int t = 0; t < m; ++t) ASSERT_EQ(seen[t], 1) << "tet " << t;
  std::printf("%d tets: %zu ranges holding %zu, %zu colours the rest\n", m, fem->ranges.size(), inside, fem->colours.size());
  EXPECT_GT(inside, static_cast<std::size_t>(m / 4));  // the ranges hold a real share

  // A bent state; K and f element by element as the reference.
  VecX x = fem->rest_x;
  for (int v = 0; v < n; ++v) {
    const double s = x[3 * v];
    x[3 * v + 2] += 0.05 * s * s;
    x[3 * v + 1] += 0.02 * std::sin(3.0 * s);
  }
  std::vector<Eigen::Triplet<double>> triplets;
  VecX f_ref = VecX::Zero(3 * n);
  for (int t = 0; t < m; ++t) {
    const auto& tet = mesh.tets[t];
    const ElementResult r = compute_element(material, fem->rest[t], gather_element(tet, x), kForce | kStiffness);
    for (int a = 0; a < 4; ++a) {
      f_ref.segment<3>(3 * tet[a]) += r.force.segment<3>(3 * a);
      for (int b = 0; b < 4; ++b)
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j) triplets.emplace_back(3 * tet[b] + i, 3 * tet[a] + j, r.stiffness(3 * b + i, 3 * a + j));
    }
  }
  SparseMat K_ref(3 * n, 3 * n);
  K_ref.setFromTriplets(triplets.begin(), triplets.end());

  const int threads = omp_get_max_threads();
  SparseMat K2 = fem->pattern, K1 = fem->pattern;
  VecX f2, f1;
  compute_forces_and_stiffness(*fem, x, f2, K2, false);
  omp_set_num_threads(1);
  compute_forces_and_stiffness(*fem, x, f1, K1, false);
  omp_set_num_threads(threads);
  const double dK = (SparseMat(K2 - K_ref)).norm() / K_ref.norm();
  const double df = (f2 - f_ref).norm() / f_ref.norm();
  std::printf("%d threads: K %.2e and f %.2e from the element-by-element sum\n", threads, dK, df);
  EXPECT_LT(dK, 1e-13);
  EXPECT_LT(df, 1e-12);
  EXPECT_TRUE(f1 == f2) << "the forces' bits depend on the thread count";
  EXPECT_TRUE(VecX(Eigen::Map<const VecX>(K1.valuePtr(), K1.nonZeros())) == VecX(Eigen::Map<const VecX>(K2.valuePtr(), K2.nonZeros())))
      << "the stiffness's bits depend on the thread count";
}

}  // namespace
}  // namespace quilt
