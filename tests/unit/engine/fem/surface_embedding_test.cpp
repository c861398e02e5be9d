// Tests for embedding points in a tet mesh (engine/fem/surface_embedding). The independent
// check is affine invariance: barycentric weights (extrapolated ones included) reproduce any
// affine map of the tet vertices exactly, so embedded points must follow x → Ax + b without
// reference to how they were found.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "quilt/engine/fem/box_mesh.hpp"
#include "quilt/engine/fem/surface_embedding.hpp"

namespace quilt {
namespace {

VecX stacked(const Mat3X& p) { return Eigen::Map<const VecX>(p.data(), p.size()); }

/// Rest positions reconstructed from the embedding.
Mat3X reconstruct(const SurfaceEmbedding& e, const TetMesh& mesh) {
  Mat3X out;
  apply_embedding(e, mesh, stacked(mesh.rest_positions), out);
  return out;
}

/// Uniform points in the box [lo, hi] (fixed seed: the test is deterministic).
Mat3X random_points(int n, const Vec3& lo, const Vec3& hi, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  Mat3X p(3, n);
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < 3; ++k) p(k, i) = lo[k] + (hi[k] - lo[k]) * u(rng);
  return p;
}

/// Distance from p to the axis-aligned box [0, size]: for a box tet mesh, the distance to the
/// nearest tet.
double box_distance(const Vec3& p, const Vec3& size) {
  return (-p).cwiseMax(p - size).cwiseMax(0.0).norm();
}

const Vec3 kSize(1.0, 0.5, 0.25);

TEST(SurfaceEmbedding, InsidePointsAreReproducedWithConvexWeights) {
  const TetMesh mesh = make_box_tet_mesh(kSize, 4, 3, 2);
  const Mat3X p = random_points(500, Vec3::Zero(), kSize, 1);
  const SurfaceEmbedding e = embed_points(mesh, p);
  ASSERT_EQ(e.tet.size(), 500u);
  ASSERT_EQ(e.weights.cols(), 500);
  EXPECT_EQ(e.outside, 0);
  EXPECT_EQ(e.max_outside_distance, 0.0);
  for (int i = 0; i < 500; ++i) {
    ASSERT_GE(e.tet[static_cast<size_t>(i)], 0);
    EXPECT_NEAR(e.weights.col(i).sum(), 1.0, 1e-14) << i;
    EXPECT_GE(e.weights.col(i).minCoeff(), -1e-9) << i;
  }
  EXPECT_LT((reconstruct(e, mesh) - p).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(SurfaceEmbedding, PointsOnSharedFacesTakeTheLowestIndexTet) {
  // Mesh vertices lie in every tet around them; the choice must not depend on the search.
  const TetMesh mesh = make_box_tet_mesh(kSize, 3, 2, 2);
  const SurfaceEmbedding e = embed_points(mesh, mesh.rest_positions);
  EXPECT_EQ(e.outside, 0);
  for (int v = 0; v < mesh.vertex_count(); ++v) {
    int lowest = -1;
    for (int t = 0; t < mesh.tet_count() && lowest < 0; ++t)
      if (std::count(mesh.tets[static_cast<size_t>(t)].begin(),
                     mesh.tets[static_cast<size_t>(t)].end(), v))
        lowest = t;
    EXPECT_EQ(e.tet[static_cast<size_t>(v)], lowest) << "vertex " << v;
  }
  EXPECT_LT((reconstruct(e, mesh) - mesh.rest_positions).cwiseAbs().maxCoeff(), 1e-14);
}

TetMesh two_tets(const Vec3& offset0, const Vec3& offset1) {
  // Two copies of the corner tet (0,0,0) (1,0,0) (0,1,0) (0,0,1), not touching.
  TetMesh m;
  m.rest_positions.resize(3, 8);
  const Vec3 corner[4] = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0), Vec3(0, 0, 1)};
  for (int k = 0; k < 4; ++k) {
    m.rest_positions.col(k) = corner[k] + offset0;
    m.rest_positions.col(4 + k) = corner[k] + offset1;
  }
  m.tets = {{0, 1, 2, 3}, {4, 5, 6, 7}};
  return m;
}

TEST(SurfaceEmbedding, OutsidePointTakesTheNearestTetNotTheFirst) {
  // (2.2, 0.1, 0.1) is 0.8 from tet 1's face x = 3 and farther from tet 0 (its nearest
  // point there is on the slanted face, more than (2.4 − 1)/√3 ≈ 0.81 away).
  const TetMesh mesh = two_tets(Vec3::Zero(), Vec3(3, 0, 0));
  const Mat3X p = Vec3(2.2, 0.1, 0.1);
  const SurfaceEmbedding e = embed_points(mesh, p);
  ASSERT_EQ(e.tet.size(), 1u);
  EXPECT_EQ(e.tet[0], 1);
  EXPECT_EQ(e.outside, 1);
  EXPECT_NEAR(e.max_outside_distance, 0.8, 1e-14);
  // Unclamped: the weight of the vertex across the face goes negative, and the extrapolation
  // still reproduces the point.
  EXPECT_LT(e.weights.col(0).minCoeff(), 0.0);
  EXPECT_NEAR(e.weights.col(0).sum(), 1.0, 1e-14);
  EXPECT_LT((reconstruct(e, mesh) - p).norm(), 1e-14);
}

TEST(SurfaceEmbedding, EquidistantTetsTieToTheLowestIndex) {
  // Tet 1 is tet 0 mirrored through the plane y = −0.5 (vertices reordered to stay positive);
  // a point on that plane is exactly 0.5 from both (all values are binary fractions, so the
  // two distances are equal in floating point too). Swapping the tets must not change the
  // chosen index.
  TetMesh mesh = two_tets(Vec3::Zero(), Vec3::Zero());
  mesh.rest_positions.col(4) = Vec3(0, -1, 0);
  mesh.rest_positions.col(5) = Vec3(1, -1, 0);
  mesh.rest_positions.col(6) = Vec3(0, -1, 1);
  mesh.rest_positions.col(7) = Vec3(0, -2, 0);
  const Mat3X q = Vec3(0.25, -0.5, 0.25);
  SurfaceEmbedding e = embed_points(mesh, q);
  EXPECT_EQ(e.tet[0], 0);
  EXPECT_EQ(e.max_outside_distance, 0.5);
  std::swap(mesh.tets[0], mesh.tets[1]);
  e = embed_points(mesh, q);
  EXPECT_EQ(e.tet[0], 0);
  EXPECT_EQ(e.max_outside_distance, 0.5);
}

TEST(SurfaceEmbedding, DistanceToTheMeshIsTheDistanceToTheBox) {
  // For a box mesh the nearest tet is at the distance from the point to the box, whichever
  // tet that is: checks the tree search against geometry, one point at a time.
  const TetMesh mesh = make_box_tet_mesh(kSize, 5, 3, 2);
  const Mat3X p = random_points(200, Vec3(-0.3, -0.3, -0.3), kSize + Vec3(0.3, 0.3, 0.3), 2);
  int outside = 0;
  for (int i = 0; i < p.cols(); ++i) {
    const Mat3X one = p.col(i);
    const SurfaceEmbedding e = embed_points(mesh, one);
    const double d = box_distance(p.col(i), kSize);
    EXPECT_NEAR(e.max_outside_distance, d, 1e-12) << "point " << i;
    if (d > 1e-9) {
      ++outside;
      EXPECT_EQ(e.outside, 1) << "point " << i;
    }
    EXPECT_LT((reconstruct(e, mesh) - one).norm(), 1e-12) << "point " << i;
  }
  EXPECT_GT(outside, 100);  // the sample does exercise the outside path
}

TEST(SurfaceEmbedding, EmbeddedPointsFollowAnAffineDeformationExactly) {
  // More than 4096 points, so apply_embedding takes its parallel path; a third lie outside
  // the mesh and ride it by extrapolation.
  const TetMesh mesh = make_box_tet_mesh(kSize, 6, 3, 2);
  const Mat3X p = random_points(6000, Vec3(-0.1, -0.1, -0.1), kSize + Vec3(0.1, 0.1, 0.1), 3);
  const SurfaceEmbedding e = embed_points(mesh, p);
  EXPECT_GT(e.outside, 1000);
  EXPECT_LT(e.max_outside_distance, 0.1 * std::sqrt(3.0) + 1e-12);

  Mat3 a;
  a << 1.2, 0.3, -0.1, -0.2, 0.9, 0.4, 0.05, -0.3, 1.1;
  const Vec3 b(0.5, -2.0, 3.0);
  const Mat3X deformed = (a * mesh.rest_positions).colwise() + b;
  Mat3X out;
  apply_embedding(e, mesh, stacked(deformed), out);
  const Mat3X expected = (a * p).colwise() + b;
  ASSERT_EQ(out.cols(), p.cols());
  EXPECT_LT((out - expected).cwiseAbs().maxCoeff(), 1e-10);
}

TEST(SurfaceEmbedding, ApplyReusesTheOutputBuffer) {
  // Called every frame: with `out` already the right size it must write in place.
  const TetMesh mesh = make_box_tet_mesh(kSize, 2, 2, 2);
  const Mat3X p = random_points(5000, Vec3::Zero(), kSize, 4);
  const SurfaceEmbedding e = embed_points(mesh, p);
  Mat3X out(3, p.cols());
  const double* before = out.data();
  apply_embedding(e, mesh, stacked(mesh.rest_positions), out);
  EXPECT_EQ(out.data(), before);
  EXPECT_LT((out - p).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(SurfaceEmbedding, ResultDoesNotDependOnPointOrder) {
  // Each point is embedded on its own: embedding a permuted set permutes the answers.
  const TetMesh mesh = make_box_tet_mesh(kSize, 4, 2, 2);
  const Mat3X p = random_points(300, Vec3(-0.2, -0.2, -0.2), kSize + Vec3(0.2, 0.2, 0.2), 5);
  Mat3X reversed = p.rowwise().reverse();
  const SurfaceEmbedding e = embed_points(mesh, p);
  const SurfaceEmbedding r = embed_points(mesh, reversed);
  EXPECT_EQ(e.outside, r.outside);
  EXPECT_EQ(e.max_outside_distance, r.max_outside_distance);
  for (int i = 0; i < 300; ++i) {
    EXPECT_EQ(e.tet[static_cast<size_t>(i)], r.tet[static_cast<size_t>(299 - i)]);
    EXPECT_EQ(e.weights.col(i), r.weights.col(299 - i));
  }
}

TEST(SurfaceEmbedding, NonFinitePointGetsNoTet) {
  const TetMesh mesh = make_box_tet_mesh(kSize, 1, 1, 1);
  Mat3X p(3, 2);
  p << 0.5, std::nan(""), 0.1, 0.1, 0.1, 0.1;
  const SurfaceEmbedding e = embed_points(mesh, p);
  EXPECT_GE(e.tet[0], 0);
  EXPECT_EQ(e.tet[1], -1);
  EXPECT_EQ(e.weights.col(1), Eigen::Vector4d::Zero());
  EXPECT_EQ(e.outside, 0);
}

TEST(SurfaceEmbedding, EmptyMeshGivesNoTet) {
  TetMesh mesh;
  const Mat3X p = Mat3X::Ones(3, 2);
  const SurfaceEmbedding e = embed_points(mesh, p);
  EXPECT_EQ(e.tet, (std::vector<int>{-1, -1}));
  Mat3X out;
  apply_embedding(e, mesh, VecX(), out);
  EXPECT_EQ(out, Mat3X::Zero(3, 2));
}

}  // namespace
}  // namespace quilt
