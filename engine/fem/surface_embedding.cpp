// Point-in-tet embedding over a bounding-volume hierarchy of tet boxes. Each query is exact in
// its choice (lowest index among containing tets, else nearest by true distance to the solid
// tet, ties to the lowest index), so the tree's shape affects speed only, never the result.
#include "quilt/engine/fem/surface_embedding.hpp"

#include "quilt/engine/util/parallel.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <utility>

#include <Eigen/LU>  // 3×3 inverse

#include "quilt/engine/error.hpp"

namespace quilt {
namespace {

constexpr double kInsideTolerance = 1e-9;  // barycentric slack for points on faces
constexpr int kLeafSize = 4;
constexpr double kInf = std::numeric_limits<double>::infinity();

/// Rest-space data of one tet for barycentric evaluation: λ(1..3) = inv · (p − a).
struct TetFrame {
  Vec3 a;
  Mat3 inv;
  Vec3 lo, hi;  ///< bounding box
};

struct Node {
  Vec3 lo, hi;
  int left = -1, right = -1;  ///< children; −1 in a leaf
  int first = 0, count = 0;   ///< leaf: range in Tree::ids
};

struct Tree {
  std::vector<Node> nodes;
  std::vector<int> ids;  ///< usable tet indices, permuted so each leaf's are contiguous
};

double box_distance2(const Vec3& p, const Vec3& lo, const Vec3& hi) {
  return (lo - p).cwiseMax(p - hi).cwiseMax(0.0).squaredNorm();
}

/// Builds the subtree over ids[first, first+count) (median split of centroids on the longest
/// axis) and returns its node index. Depth is ⌈log2(count / kLeafSize)⌉ whatever the geometry.
int build(Tree& tree, const std::vector<TetFrame>& frames, int first, int count) {
  const int index = static_cast<int>(tree.nodes.size());
  tree.nodes.emplace_back();
  Vec3 lo = Vec3::Constant(kInf), hi = Vec3::Constant(-kInf);
  Vec3 clo = lo, chi = hi;  // centroid bounds
  for (int i = first; i < first + count; ++i) {
    const TetFrame& f = frames[static_cast<size_t>(tree.ids[static_cast<size_t>(i)])];
    lo = lo.cwiseMin(f.lo);
    hi = hi.cwiseMax(f.hi);
    const Vec3 c = 0.5 * (f.lo + f.hi);
    clo = clo.cwiseMin(c);
    chi = chi.cwiseMax(c);
  }
  tree.nodes[static_cast<size_t>(index)].lo = lo;
  tree.nodes[static_cast<size_t>(index)].hi = hi;
  if (count <= kLeafSize) {
    tree.nodes[static_cast<size_t>(index)].first = first;
    tree.nodes[static_cast<size_t>(index)].count = count;
    return index;
  }
  int axis = 0;
  (chi - clo).maxCoeff(&axis);
  const int half = count / 2;
  auto begin = tree.ids.begin() + first;
  std::nth_element(begin, begin + half, begin + count, [&](int s, int t) {
    const double cs =
        frames[static_cast<size_t>(s)].lo[axis] + frames[static_cast<size_t>(s)].hi[axis];
    const double ct =
        frames[static_cast<size_t>(t)].lo[axis] + frames[static_cast<size_t>(t)].hi[axis];
    return cs < ct || (cs == ct && s < t);
  });
  const int left = build(tree, frames, first, half);
  const int right = build(tree, frames, first + half, count - half);
  tree.nodes[static_cast<size_t>(index)].left = left;
  tree.nodes[static_cast<size_t>(index)].right = right;
  return index;
}

/// Barycentric coordinates (λ0..λ3) of p in the tet.
Eigen::Vector4d barycentric(const TetFrame& f, const Vec3& p) {
  const Vec3 l = f.inv * (p - f.a);
  return {1.0 - l.sum(), l[0], l[1], l[2]};
}

/// Squared distance from p to triangle (a, b, c) (Ericson, Real-Time Collision Detection 5.1.5).
double triangle_distance2(const Vec3& p, const Vec3& a, const Vec3& b, const Vec3& c) {
  const Vec3 ab = b - a, ac = c - a, ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return ap.squaredNorm();
  const Vec3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return bp.squaredNorm();
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return (ap - (d1 / (d1 - d3)) * ab).squaredNorm();
  const Vec3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return cp.squaredNorm();
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return (ap - (d2 / (d2 - d6)) * ac).squaredNorm();
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return (bp - ((d4 - d3) / ((d4 - d3) + (d5 - d6))) * (c - b)).squaredNorm();
  const double denom = 1.0 / (va + vb + vc);
  return (ap - (vb * denom) * ab - (vc * denom) * ac).squaredNorm();
}

/// Squared distance from p to the solid tet. The nearest point of a convex solid to an outside
/// point lies on a face whose plane separates them, i.e. one opposite a vertex with λ < 0.
double tet_distance2(const TetMesh& mesh, int t, const Eigen::Vector4d& lambda, const Vec3& p) {
  static constexpr int kFace[4][3] = {{1, 2, 3}, {0, 2, 3}, {0, 1, 3}, {0, 1, 2}};
  const auto& v = mesh.tets[static_cast<size_t>(t)];
  double best = kInf;
  for (int i = 0; i < 4; ++i) {
    if (lambda[i] >= 0) continue;
    best = std::min(
        best, triangle_distance2(p, mesh.rest_positions.col(v[static_cast<size_t>(kFace[i][0])]),
                                 mesh.rest_positions.col(v[static_cast<size_t>(kFace[i][1])]),
                                 mesh.rest_positions.col(v[static_cast<size_t>(kFace[i][2])])));
  }
  return best == kInf ? 0.0 : best;
}

/// Lowest-index tet containing p (every λ ≥ −kInsideTolerance), or −1.
int find_containing(const Tree& tree, const std::vector<TetFrame>& frames, const Vec3& p,
                    double box_slack, std::vector<int>& stack) {
  int found = -1;
  stack.assign(1, 0);
  while (!stack.empty()) {
    const Node& n = tree.nodes[static_cast<size_t>(stack.back())];
    stack.pop_back();
    if ((p.array() < n.lo.array() - box_slack).any() ||
        (p.array() > n.hi.array() + box_slack).any())
      continue;
    if (n.left >= 0) {
      stack.push_back(n.left);
      stack.push_back(n.right);
      continue;
    }
    for (int i = n.first; i < n.first + n.count; ++i) {
      const int t = tree.ids[static_cast<size_t>(i)];
      if (found >= 0 && t > found) continue;
      if (barycentric(frames[static_cast<size_t>(t)], p).minCoeff() >= -kInsideTolerance) found = t;
    }
  }
  return found;
}

/// Nearest tet to p (ties to the lowest index) and the squared distance to it.
std::pair<int, double> find_nearest(const Tree& tree, const std::vector<TetFrame>& frames,
                                    const TetMesh& mesh, const Vec3& p, std::vector<int>& stack) {
  int best = -1;
  double best_d2 = kInf;
  stack.assign(1, 0);
  while (!stack.empty()) {
    const Node& n = tree.nodes[static_cast<size_t>(stack.back())];
    stack.pop_back();
    // Equal distances are still visited: they may hold a lower-index tie.
    if (box_distance2(p, n.lo, n.hi) > best_d2) continue;
    if (n.left >= 0) {
      const Node& l = tree.nodes[static_cast<size_t>(n.left)];
      const Node& r = tree.nodes[static_cast<size_t>(n.right)];
      const bool left_first = box_distance2(p, l.lo, l.hi) <= box_distance2(p, r.lo, r.hi);
      stack.push_back(left_first ? n.right : n.left);  // nearer child popped first
      stack.push_back(left_first ? n.left : n.right);
      continue;
    }
    for (int i = n.first; i < n.first + n.count; ++i) {
      const int t = tree.ids[static_cast<size_t>(i)];
      const TetFrame& f = frames[static_cast<size_t>(t)];
      if (box_distance2(p, f.lo, f.hi) > best_d2) continue;
      const double d2 = tet_distance2(mesh, t, barycentric(f, p), p);
      if (d2 < best_d2 || (d2 == best_d2 && t < best)) best = t, best_d2 = d2;
    }
  }
  return {best, best_d2};
}

}  // namespace

SurfaceEmbedding embed_points(const TetMesh& mesh, const Mat3X& points) {
  const Eigen::Index m = points.cols();
  const int tets = mesh.tet_count();
  SurfaceEmbedding emb;
  emb.tet.assign(static_cast<size_t>(m), -1);
  emb.weights.setZero(4, m);

  // Rest frames; zero-volume tets (by mesh_check's measure, 1e-12 · bbox diagonal³) are left
  // out of the tree since their barycentrics are meaningless.
  const double diag =
      mesh.vertex_count() > 0
          ? (mesh.rest_positions.rowwise().maxCoeff() - mesh.rest_positions.rowwise().minCoeff())
                .norm()
          : 0.0;
  const double min_det = 6.0 * 1e-12 * diag * diag * diag;
  std::vector<TetFrame> frames(static_cast<size_t>(tets));
  std::vector<char> usable(static_cast<size_t>(tets), 0);
#pragma omp parallel for schedule(static) if (tets > 4096)
  for (int t = 0; t < tets; ++t) {
    const auto& v = mesh.tets[static_cast<size_t>(t)];
    TetFrame& f = frames[static_cast<size_t>(t)];
    f.a = mesh.rest_positions.col(v[0]);
    Mat3 e;
    for (int k = 0; k < 3; ++k)
      e.col(k) = mesh.rest_positions.col(v[static_cast<size_t>(k + 1)]) - f.a;
    f.lo = f.a.cwiseMin(f.a + e.col(0)).cwiseMin(f.a + e.col(1)).cwiseMin(f.a + e.col(2));
    f.hi = f.a.cwiseMax(f.a + e.col(0)).cwiseMax(f.a + e.col(1)).cwiseMax(f.a + e.col(2));
    const double det = e.determinant();
    if (std::abs(det) > min_det && std::isfinite(det)) {
      f.inv = e.inverse();
      usable[static_cast<size_t>(t)] = f.inv.allFinite();
    }
  }
  Tree tree;
  for (int t = 0; t < tets; ++t)
    if (usable[static_cast<size_t>(t)]) tree.ids.push_back(t);
  if (tree.ids.empty()) return emb;
  tree.nodes.reserve(2 * tree.ids.size() / kLeafSize + 2);
  build(tree, frames, 0, static_cast<int>(tree.ids.size()));

  const double box_slack = 1e-8 * diag;  // covers λ ≥ −1e-9 just outside a tet's box
  std::vector<double> outside_distance(static_cast<size_t>(m), -1.0);
  // A thread team costs more than a few hundred queries.
#pragma omp parallel if (m > 256)
  {
    std::vector<int> stack;
    stack.reserve(128);
#pragma omp for schedule(dynamic, 256)
    for (Eigen::Index i = 0; i < m; ++i) {
      const Vec3 p = points.col(i);
      if (!p.allFinite()) continue;  // left at tet −1: no tet is near NaN
      int t = find_containing(tree, frames, p, box_slack, stack);
      if (t < 0) {
        const auto [nearest, d2] = find_nearest(tree, frames, mesh, p, stack);
        t = nearest;
        outside_distance[static_cast<size_t>(i)] = std::sqrt(d2);
      }
      emb.tet[static_cast<size_t>(i)] = t;
      if (t >= 0) emb.weights.col(i) = barycentric(frames[static_cast<size_t>(t)], p);
    }
  }
  for (double d : outside_distance)
    if (d >= 0) {
      ++emb.outside;
      emb.max_outside_distance = std::max(emb.max_outside_distance, d);
    }
  return emb;
}

void apply_embedding(const SurfaceEmbedding& embedding, const TetMesh& mesh,
                     const Eigen::Ref<const VecX>& x, Mat3X& out) {
  const auto m = static_cast<Eigen::Index>(embedding.tet.size());
  QUILT_ASSERT(embedding.weights.cols() == m, "embedding weights and tets differ in count");
  QUILT_ASSERT(x.size() == 3 * static_cast<Eigen::Index>(mesh.vertex_count()),
               "x must stack 3 coordinates per mesh vertex");
  if (out.cols() != m) out.resize(3, m);
  for_each_index_static(static_cast<int>(m), m > 4096, [&](int ii) {
    const Eigen::Index i = ii;
    const int t = embedding.tet[static_cast<size_t>(i)];
    if (t < 0) {
      out.col(i).setZero();
      return;
    }
    const auto& v = mesh.tets[static_cast<size_t>(t)];
    Vec3 p = Vec3::Zero();
    for (int k = 0; k < 4; ++k)
      p += embedding.weights(k, i) *
           x.segment<3>(3 * static_cast<Eigen::Index>(v[static_cast<size_t>(k)]));
    out.col(i) = p;
  });
}

}  // namespace quilt
