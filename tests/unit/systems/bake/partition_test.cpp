// Tests for the partition bake (systems/bake/partition, DESIGN §2 "Partition", "Domain state"):
// planes / boxes / labels on a generated box with expected values computed independently from
// vertex coordinates, METIS on the shared meshes, validation errors, anchoring and PLY export.
#include <gtest/gtest.h>

#include <Eigen/Dense>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "quilt/engine/io/atomic_file.hpp"
#include "quilt/engine/fem/fem_assembly.hpp"
#include "quilt/engine/io/mesh_io.hpp"
#include "systems/bake/partition.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;

constexpr double kDensity = 1000.0;

std::string join(const Warnings& w) {
  std::string s;
  for (const auto& x : w) s += x + "\n";
  return s;
}

std::string write_file(const std::string& name, const std::string& text) {
  const std::string path = (fs::path(test::scratch_dir("partition")) / name).string();
  std::ofstream(path, std::ios::binary) << text;
  return path;
}

// The 1 × 0.2 × 0.2 box with 20 × 4 × 4 cells: vertex (i,j,k) = (0.05 i, 0.05 j, 0.05 k).
TetMesh box() { return make_box_tet_mesh(Vec3(1, 0.2, 0.2), 20, 4, 4); }
constexpr int kLayer = 25;  // vertices per x-layer, contiguous: (i*5 + j)*5 + k

PartitionSettings planes(std::vector<Eigen::Vector4d> p) {
  PartitionSettings s;
  s.method = PartitionMethod::Planes;
  s.planes = std::move(p);
  return s;
}

PartitionData expect_partition(const TetMesh& mesh, const PartitionSettings& s, Warnings& w,
                               const std::vector<char>& pinned = {}) {
  auto r = compute_partition(mesh, compute_lumped_masses(mesh, kDensity), pinned, s, w);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  return r.ok() ? std::move(r).value() : PartitionData{};
}

/// Structural invariants every partition must satisfy, checked from the mesh alone.
void expect_consistent(const TetMesh& mesh, const PartitionData& p) {
  const int n = mesh.vertex_count();
  ASSERT_EQ(static_cast<int>(p.domain_of_vertex.size()), n);
  ASSERT_EQ(static_cast<int>(p.local_index.size()), n);
  const int d = p.domain_count();
  // Every vertex in exactly one domain, at its local index; lists ascending.
  std::vector<int> seen(n, 0);
  int nv = 0;
  for (int i = 0; i < d; ++i) {
    const auto& dom = p.domains[i];
    EXPECT_TRUE(std::is_sorted(dom.vertices.begin(), dom.vertices.end()));
    EXPECT_TRUE(std::is_sorted(dom.elements.begin(), dom.elements.end()));
    for (int k = 0; k < static_cast<int>(dom.vertices.size()); ++k) {
      const int v = dom.vertices[k];
      ++seen[v];
      EXPECT_EQ(p.domain_of_vertex[v], i);
      EXPECT_EQ(p.local_index[v], k);
    }
    nv += static_cast<int>(dom.vertices.size());
  }
  EXPECT_EQ(nv, n);
  for (int v = 0; v < n; ++v) ASSERT_EQ(seen[v], 1) << "vertex " << v;
  // Ids dense and ordered by smallest vertex.
  for (int i = 1; i < d; ++i) EXPECT_LT(p.domains[i - 1].vertices[0], p.domains[i].vertices[0]);

  // Every tet exactly once: own element of the one domain of its vertices, or coupling.
  std::vector<int> used(mesh.tet_count(), 0);
  int ne = 0;
  for (int i = 0; i < d; ++i)
    for (int e : p.domains[i].elements) {
      ++used[e];
      ++ne;
      for (int v : mesh.tets[e]) EXPECT_EQ(p.domain_of_vertex[v], i) << "tet " << e;
    }
  EXPECT_TRUE(std::is_sorted(p.coupling_elements.begin(), p.coupling_elements.end()));
  std::map<std::pair<int, int>, std::vector<int>> pairs;  // recomputed from the vertices
  for (int e : p.coupling_elements) {
    ++used[e];
    std::set<int> ds;
    for (int v : mesh.tets[e]) ds.insert(p.domain_of_vertex[v]);
    EXPECT_GE(ds.size(), 2u) << "coupling tet " << e << " lies in one domain";
    for (int a : ds)
      for (int b : ds)
        if (a < b) pairs[{a, b}].push_back(e);
  }
  EXPECT_EQ(ne + static_cast<int>(p.coupling_elements.size()), mesh.tet_count());
  for (int e = 0; e < mesh.tet_count(); ++e) ASSERT_EQ(used[e], 1) << "tet " << e;

  // Interfaces sorted by (a, b), a < b, exactly the recomputed pairs, each element touching both.
  ASSERT_EQ(p.interfaces.size(), pairs.size());
  auto it = pairs.begin();
  for (size_t k = 0; k < p.interfaces.size(); ++k, ++it) {
    const auto& f = p.interfaces[k];
    EXPECT_LT(f.a, f.b);
    if (k > 0) {
      EXPECT_LT(std::make_pair(p.interfaces[k - 1].a, p.interfaces[k - 1].b),
                std::make_pair(f.a, f.b));
    }
    EXPECT_EQ(std::make_pair(f.a, f.b), it->first);
    EXPECT_EQ(f.elements, it->second) << "interface " << f.a << "-" << f.b;
    for (int e : f.elements) {
      bool ta = false, tb = false;
      for (int v : mesh.tets[e]) {
        ta |= p.domain_of_vertex[v] == f.a;
        tb |= p.domain_of_vertex[v] == f.b;
      }
      EXPECT_TRUE(ta && tb) << "interface " << f.a << "-" << f.b << " tet " << e;
    }
  }
}

/// Σ m_k (|X̂|² I − X̂X̂ᵀ) summed entry by entry, independent of the library's formula layout.
Mat3 direct_inertia(const TetMesh& mesh, const VecX& m, const std::vector<int>& verts,
                    const Vec3& c) {
  Mat3 J = Mat3::Zero();
  for (int v : verts) {
    const Vec3 r = mesh.rest_positions.col(v) - c;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) J(a, b) += m[v] * ((a == b ? r.squaredNorm() : 0.0) - r[a] * r[b]);
  }
  return J;
}

// ---- planes ----------------------------------------------------------------------------------

TEST(Partition, OnePlaneSplitsTheBoxInTwo) {
  const TetMesh mesh = box();
  const VecX m = compute_lumped_masses(mesh, kDensity);
  Warnings w;
  const PartitionData p = expect_partition(mesh, planes({Eigen::Vector4d(1, 0, 0, 0.5)}), w);
  EXPECT_TRUE(w.empty()) << join(w);
  ASSERT_EQ(p.domain_count(), 2);
  expect_consistent(mesh, p);

  // Vertices with x ≤ 0.5 (layers 0..10; the plane holds layer 10) are domain 0.
  for (int v = 0; v < mesh.vertex_count(); ++v)
    EXPECT_EQ(p.domain_of_vertex[v], mesh.rest_positions(0, v) > 0.5 ? 1 : 0) << v;
  EXPECT_EQ(p.domains[0].vertices.size(), 11u * kLayer);
  EXPECT_EQ(p.domains[1].vertices.size(), 10u * kLayer);

  // Coupling elements: exactly the tets straddling the plane (the 6·4·4 tets of cell layer 10).
  std::vector<int> straddle;
  for (int e = 0; e < mesh.tet_count(); ++e) {
    double lo = 1e9, hi = -1e9;
    for (int v : mesh.tets[e]) {
      lo = std::min(lo, mesh.rest_positions(0, v));
      hi = std::max(hi, mesh.rest_positions(0, v));
    }
    if (lo <= 0.5 && hi > 0.5) straddle.push_back(e);
  }
  EXPECT_EQ(straddle.size(), 96u);
  EXPECT_EQ(p.coupling_elements, straddle);
  ASSERT_EQ(p.interfaces.size(), 1u);
  EXPECT_EQ(p.interfaces[0].a, 0);
  EXPECT_EQ(p.interfaces[0].b, 1);
  EXPECT_EQ(p.interfaces[0].elements, straddle);
  EXPECT_EQ(p.domains[0].elements.size(), 10u * 96);
  EXPECT_EQ(p.domains[1].elements.size(), 9u * 96);
  EXPECT_EQ(p.domains[0].elements.size() + p.domains[1].elements.size() + straddle.size(),
            static_cast<size_t>(mesh.tet_count()));

  // Masses: each cell gives half its mass to each of its two x-layers (every Kuhn tet has 1, 2
  // or 3 of its vertices on the low face, twice each), so in units of a cell layer's mass
  // M = ρ·0.05·0.04 the end layers weigh 1/2 and inner layers 1.
  const double total = kDensity * 1.0 * 0.2 * 0.2, layer_mass = total / 20;
  EXPECT_NEAR(p.domains[0].mass + p.domains[1].mass, total, 1e-12 * total);
  EXPECT_NEAR(p.domains[0].mass, 10.5 * layer_mass, 1e-12 * total);
  EXPECT_NEAR(p.domains[1].mass, 9.5 * layer_mass, 1e-12 * total);
  // Centres: x̄ = Σ w_i x_i / Σ w_i over the layers, ȳ = z̄ = 0.1 by symmetry.
  const double x0 = (0.05 * 55) / 10.5;                     // layers 0 (w ½) .. 10
  const double x1 = (0.05 * (11 + 19) * 9 / 2 + 0.5) / 9.5;  // layers 11..19, 20 (w ½)
  EXPECT_LT((p.domains[0].rest_com - Vec3(x0, 0.1, 0.1)).norm(), 1e-12) << p.domains[0].rest_com;
  EXPECT_LT((p.domains[1].rest_com - Vec3(x1, 0.1, 0.1)).norm(), 1e-12) << p.domains[1].rest_com;

  for (const auto& dom : p.domains) {
    EXPECT_EQ(dom.pieces, 1);
    EXPECT_FALSE(dom.anchored);
    const Mat3& J = dom.rest_inertia;
    EXPECT_EQ((J - J.transpose()).norm(), 0.0);
    const Mat3 Jd = direct_inertia(mesh, m, dom.vertices, dom.rest_com);
    EXPECT_LT((J - Jd).norm(), 1e-12 * Jd.norm()) << J << "\n\n" << Jd;
    // Positive definite, and the slab is longest along x: smallest moment about x.
    Eigen::SelfAdjointEigenSolver<Mat3> es(J);
    EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);
    EXPECT_LT(J(0, 0), J(1, 1));
  }
}

TEST(Partition, ThreePlanesGiveTetsTouchingThreeAndFourDomains) {
  const TetMesh mesh = box();
  Warnings w;
  // Off-grid planes: x between layers 10/11, y between 2/3, z between 1/2 → 8 cells.
  const PartitionData p = expect_partition(
      mesh,
      planes({Eigen::Vector4d(1, 0, 0, 0.52), Eigen::Vector4d(0, 1, 0, 0.11),
              Eigen::Vector4d(0, 0, 1, 0.09)}),
      w);
  EXPECT_TRUE(w.empty()) << join(w);
  ASSERT_EQ(p.domain_count(), 8);
  expect_consistent(mesh, p);

  // Independent cell id from coordinates; domains renumbered by smallest vertex, so build the
  // map cell -> domain from the vertex with the smallest id in each cell.
  auto cell = [&](int v) {
    const Vec3 x = mesh.rest_positions.col(v);
    return (x.x() > 0.52 ? 1 : 0) | (x.y() > 0.11 ? 2 : 0) | (x.z() > 0.09 ? 4 : 0);
  };
  std::map<int, int> first;  // cell -> smallest vertex
  for (int v = mesh.vertex_count() - 1; v >= 0; --v) first[cell(v)] = v;
  std::vector<std::pair<int, int>> order;  // (smallest vertex, cell)
  for (auto [c, v] : first) order.push_back({v, c});
  std::sort(order.begin(), order.end());
  std::map<int, int> dom_of_cell;
  for (int i = 0; i < static_cast<int>(order.size()); ++i) dom_of_cell[order[i].second] = i;
  for (int v = 0; v < mesh.vertex_count(); ++v)
    ASSERT_EQ(p.domain_of_vertex[v], dom_of_cell[cell(v)]) << v;

  // Every tet touching k ≥ 3 domains appears in each of its k(k−1)/2 pairs.
  int three = 0, four = 0;
  for (int e : p.coupling_elements) {
    std::set<int> ds;
    for (int v : mesh.tets[e]) ds.insert(p.domain_of_vertex[v]);
    if (ds.size() == 3) ++three;
    if (ds.size() == 4) ++four;
    int found = 0;
    for (const auto& f : p.interfaces)
      if (std::binary_search(f.elements.begin(), f.elements.end(), e)) {
        EXPECT_TRUE(ds.count(f.a) && ds.count(f.b));
        ++found;
      }
    EXPECT_EQ(found, static_cast<int>(ds.size() * (ds.size() - 1) / 2)) << "tet " << e;
  }
  EXPECT_GT(three, 0);
  EXPECT_GT(four, 0);
  // 12 interfaces: the 8 cells' face neighbours (12 pairs) plus edge/corner pairs touched
  // only through multi-domain tets; at least the 12 face neighbours must be present.
  EXPECT_GE(p.interfaces.size(), 12u);
}

TEST(Partition, SingleAndMetisCountOneGiveOneDomain) {
  const TetMesh mesh = box();
  const VecX m = compute_lumped_masses(mesh, kDensity);
  for (auto method : {PartitionMethod::Single, PartitionMethod::Metis}) {
    PartitionSettings s;
    s.method = method;
    s.count = 1;
    Warnings w;
    const PartitionData p = expect_partition(mesh, s, w);
    EXPECT_TRUE(w.empty()) << join(w);
    ASSERT_EQ(p.domain_count(), 1);
    expect_consistent(mesh, p);
    EXPECT_TRUE(p.coupling_elements.empty());
    EXPECT_TRUE(p.interfaces.empty());
    EXPECT_EQ(p.domains[0].elements.size(), static_cast<size_t>(mesh.tet_count()));
    EXPECT_NEAR(p.domains[0].mass, m.sum(), 1e-12 * m.sum());
    EXPECT_LT((p.domains[0].rest_com - Vec3(0.5, 0.1, 0.1)).norm(), 1e-12);
  }
}

// ---- boxes -----------------------------------------------------------------------------------

PartitionSettings boxes(std::vector<std::pair<Vec3, Vec3>> b) {
  PartitionSettings s;
  s.method = PartitionMethod::Boxes;
  s.boxes = std::move(b);
  return s;
}

TEST(Partition, BoxesFirstBoxWinsAndTheRestFormOneDomain) {
  const TetMesh mesh = box();
  const Vec3 big(1, 1, 1);
  // A: x ≤ 0.32 (layers 0..6); B: 0.22 ≤ x ≤ 0.61 overlaps A on layers 5, 6, which A keeps,
  // so B holds layers 7..12; the remainder holds 13..20.
  Warnings w;
  const PartitionData p = expect_partition(
      mesh, boxes({{-big, Vec3(0.32, 1, 1)}, {Vec3(0.22, -1, -1), Vec3(0.61, 1, 1)}}), w);
  EXPECT_TRUE(w.empty()) << join(w);
  ASSERT_EQ(p.domain_count(), 3);
  expect_consistent(mesh, p);
  for (int v = 0; v < mesh.vertex_count(); ++v) {
    const double x = mesh.rest_positions(0, v);
    const int expected = x <= 0.32 ? 0 : (x <= 0.61 ? 1 : 2);
    ASSERT_EQ(p.domain_of_vertex[v], expected) << v;
  }
  EXPECT_EQ(p.domains[0].vertices.size(), 7u * kLayer);
  EXPECT_EQ(p.domains[1].vertices.size(), 6u * kLayer);
  EXPECT_EQ(p.domains[2].vertices.size(), 8u * kLayer);
  ASSERT_EQ(p.interfaces.size(), 2u);
  EXPECT_EQ(std::make_pair(p.interfaces[0].a, p.interfaces[0].b), std::make_pair(0, 1));
  EXPECT_EQ(std::make_pair(p.interfaces[1].a, p.interfaces[1].b), std::make_pair(1, 2));
}

TEST(Partition, BoxesRenumberByFirstVertexAndDropEmptyBoxes) {
  const TetMesh mesh = box();
  // Box 0 contains nothing (dropped), box 1 is the far end; the remainder holds vertex 0 and so
  // becomes domain 0.
  Warnings w;
  const PartitionData p = expect_partition(
      mesh, boxes({{Vec3(5, 5, 5), Vec3(6, 6, 6)}, {Vec3(0.72, -1, -1), Vec3(2, 1, 1)}}), w);
  EXPECT_TRUE(w.empty()) << join(w);
  ASSERT_EQ(p.domain_count(), 2);
  expect_consistent(mesh, p);
  for (int v = 0; v < mesh.vertex_count(); ++v)
    ASSERT_EQ(p.domain_of_vertex[v], mesh.rest_positions(0, v) >= 0.72 ? 1 : 0) << v;
}

TEST(Partition, DisconnectedDomainIsWarnedAbout) {
  const TetMesh mesh = box();
  // A middle box (layers 7..12) leaves the remainder in two pieces: layers 0..6 and 13..20.
  Warnings w;
  const PartitionData p =
      expect_partition(mesh, boxes({{Vec3(0.32, -1, -1), Vec3(0.61, 1, 1)}}), w);
  ASSERT_EQ(p.domain_count(), 2);
  expect_consistent(mesh, p);
  EXPECT_EQ(p.domains[0].pieces, 2);  // remainder, holds vertex 0
  EXPECT_EQ(p.domains[1].pieces, 1);
  ASSERT_EQ(w.size(), 1u) << join(w);
  EXPECT_NE(w[0].find("domain 0 is in 2 disconnected pieces (sizes 200, 175)"), std::string::npos)
      << w[0];
}

// ---- labels ----------------------------------------------------------------------------------

/// One line per x-layer: label(i) for its 25 vertices.
template <class F>
std::string layer_labels(int layers, F label) {
  std::ostringstream os;
  os << "# partition labels, one per vertex\n";
  for (int i = 0; i < layers; ++i) {
    for (int k = 0; k < kLayer; ++k) os << label(i) << (k + 1 < kLayer ? " " : "");
    os << "   # layer " << i << "\n";
  }
  return os.str();
}

PartitionSettings labels(const std::string& path) {
  PartitionSettings s;
  s.method = PartitionMethod::Labels;
  s.labels_path = path;
  return s;
}

TEST(Partition, LabelsFileIsReadAndRenumberedInOrderOfFirstAppearance) {
  const TetMesh mesh = box();
  // 7 7 ... on layers 0..9, then 3, then -2 on 15..20: renumbered 0, 1, 2.
  const std::string path = write_file("labels_ok.txt", layer_labels(21, [](int i) {
                                        return i < 10 ? 7 : (i < 15 ? 3 : -2);
                                      }));
  Warnings w;
  const PartitionData p = expect_partition(mesh, labels(path), w);
  EXPECT_TRUE(w.empty()) << join(w);
  ASSERT_EQ(p.domain_count(), 3);
  expect_consistent(mesh, p);
  for (int v = 0; v < mesh.vertex_count(); ++v) {
    const int i = v / kLayer;
    ASSERT_EQ(p.domain_of_vertex[v], i < 10 ? 0 : (i < 15 ? 1 : 2)) << v;
  }
}

void expect_error(const Result<PartitionData>& r, const std::string& file, int line,
                  const std::string& complaint) {
  ASSERT_FALSE(r.ok()) << "partition succeeded but should not";
  const std::string s = r.error().to_string();
  if (!file.empty()) {
    EXPECT_NE(s.find(fs::path(file).filename().string()), std::string::npos) << s;
  }
  if (line > 0) {
    EXPECT_EQ(r.error().line, line) << s;
    std::string at = ":";
    at += std::to_string(line);
    at += ": ";
    EXPECT_NE(s.find(at), std::string::npos) << s;
  }
  EXPECT_NE(s.find(complaint), std::string::npos) << s;
}

Result<PartitionData> partition(const TetMesh& mesh, const PartitionSettings& s,
                                const std::vector<char>& pinned = {}) {
  Warnings w;
  return compute_partition(mesh, compute_lumped_masses(mesh, kDensity), pinned, s, w);
}

TEST(Partition, LabelsWrongCountNamesFileAndLine) {
  const TetMesh mesh = box();
  // 20 layers: one layer short; the file has 21 lines (a comment then 20 label lines).
  const std::string shortp =
      write_file("labels_short.txt", layer_labels(20, [](int i) { return i / 10; }));
  expect_error(partition(mesh, labels(shortp)), shortp, 21, "500 labels");
  // 22 layers: the first extra label is on line 23.
  const std::string longp =
      write_file("labels_long.txt", layer_labels(22, [](int i) { return i / 11; }));
  expect_error(partition(mesh, labels(longp)), longp, 23, "more labels");
}

TEST(Partition, LabelsNonIntegerNamesLine) {
  const TetMesh mesh = box();
  std::string text = layer_labels(21, [](int i) { return i / 11; });
  // Replace the first label of layer 2 (line 4) with "1.5", then with "x".
  const size_t line4 = [&] {
    size_t pos = 0;
    for (int k = 0; k < 3; ++k) pos = text.find('\n', pos) + 1;
    return pos;
  }();
  const std::string t1 = text.substr(0, line4) + "1.5" + text.substr(line4 + 1);
  const std::string p1 = write_file("labels_float.txt", t1);
  expect_error(partition(mesh, labels(p1)), p1, 4, "'1.5' is not an integer");
  const std::string t2 = text.substr(0, line4) + "x" + text.substr(line4 + 1);
  const std::string p2 = write_file("labels_word.txt", t2);
  expect_error(partition(mesh, labels(p2)), p2, 4, "'x' is not an integer");
  expect_error(partition(mesh, labels(p2 + ".missing")), p2 + ".missing", 0, "cannot open");
}

// ---- validation errors ----------------------------------------------------------------------

TEST(Partition, TinyDomainIsAnErrorNamingIt) {
  const TetMesh mesh = box();
  // x + y + z > 1.38 holds only at the far corner (1, 0.2, 0.2): a 1-vertex domain, id 1.
  expect_error(partition(mesh, planes({Eigen::Vector4d(1, 1, 1, 1.38)})), "", 0,
               "domain 1 (planes): 1 vertex");
  // A whole y-z face layer (25 vertices, no own tets) is also rejected.
  expect_error(partition(mesh, planes({Eigen::Vector4d(1, 0, 0, 0.97)})), "", 0,
               "domain 1 (planes): 25 vertices and 0 own elements");
}

TEST(Partition, MetisCountAboveQuarterOfVerticesIsAnError) {
  const TetMesh tiny = make_box_tet_mesh(Vec3(1, 1, 1), 1, 1, 1);  // 8 vertices
  PartitionSettings s;
  s.method = PartitionMethod::Metis;
  s.count = 3;
  expect_error(partition(tiny, s), "", 0, "n/4");
  s.count = 0;
  expect_error(partition(tiny, s), "", 0, "at least 1");
}

TEST(Partition, InputSizesAreChecked) {
  const TetMesh mesh = box();
  Warnings w;
  PartitionSettings s;
  auto r = compute_partition(mesh, VecX::Ones(3), {}, s, w);
  expect_error(r, "", 0, "vertex_mass");
  auto r2 = compute_partition(mesh, compute_lumped_masses(mesh, kDensity), std::vector<char>(3, 0),
                              s, w);
  expect_error(r2, "", 0, "pinned");
  expect_error(partition(mesh, planes({Eigen::Vector4d(0, 0, 0, 1)})), "", 0, "non-zero normal");
}

TEST(Partition, PinnedVerticesAnchorTheirDomain) {
  const TetMesh mesh = box();
  std::vector<char> pinned(mesh.vertex_count(), 0);
  for (int v = 0; v < mesh.vertex_count(); ++v) pinned[v] = mesh.rest_positions(0, v) == 0.0;
  Warnings w;
  const PartitionData p = expect_partition(
      mesh, planes({Eigen::Vector4d(1, 0, 0, 0.32), Eigen::Vector4d(1, 0, 0, 0.67)}), w, pinned);
  ASSERT_EQ(p.domain_count(), 3);
  EXPECT_TRUE(p.domains[0].anchored);
  EXPECT_FALSE(p.domains[1].anchored);
  EXPECT_FALSE(p.domains[2].anchored);
  // Pin the far end instead: only the last domain is anchored.
  for (int v = 0; v < mesh.vertex_count(); ++v) pinned[v] = mesh.rest_positions(0, v) == 1.0;
  const PartitionData q = expect_partition(
      mesh, planes({Eigen::Vector4d(1, 0, 0, 0.32), Eigen::Vector4d(1, 0, 0, 0.67)}), w, pinned);
  ASSERT_EQ(q.domain_count(), 3);
  EXPECT_FALSE(q.domains[0].anchored);
  EXPECT_FALSE(q.domains[1].anchored);
  EXPECT_TRUE(q.domains[2].anchored);
  EXPECT_TRUE(w.empty()) << join(w);
}

// ---- METIS on the shared meshes --------------------------------------------------------------

void check_metis(const std::string& rel, int count) {
  const auto path = test::shared_mesh_path(rel);
  if (!path) GTEST_SKIP() << rel << " not found";
  Warnings lw;
  auto mesh = load_tet_mesh(*path, lw);
  ASSERT_TRUE(mesh.ok()) << mesh.error().to_string();
  for (const auto& x : lw) std::printf("  [%s] load warning: %s\n", rel.c_str(), x.c_str());
  PartitionSettings s;
  s.method = PartitionMethod::Metis;
  s.count = count;
  s.seed = 7;
  Warnings w1, w2, w3;
  const PartitionData a = expect_partition(*mesh, s, w1);
  const PartitionData b = expect_partition(*mesh, s, w2);
  s.seed = 8;
  const PartitionData c = expect_partition(*mesh, s, w3);
  // Disconnected pieces are allowed with METIS (a warning, not an error); report them.
  for (const auto& x : w1) std::printf("  [%s k=%d] warning: %s\n", rel.c_str(), count, x.c_str());
  ASSERT_EQ(a.domain_count(), count);
  expect_consistent(*mesh, a);
  expect_consistent(*mesh, c);
  EXPECT_FALSE(a.coupling_elements.empty());
  // Same seed, identical partition; a different seed may differ.
  EXPECT_EQ(a.domain_of_vertex, b.domain_of_vertex);
  EXPECT_EQ(a.coupling_elements, b.coupling_elements);
  EXPECT_EQ(w1, w2);
  const VecX m = compute_lumped_masses(*mesh, kDensity);
  double msum = 0.0;
  size_t smallest = mesh->vertex_count(), largest = 0;
  for (const auto& d : a.domains) {
    msum += d.mass;
    smallest = std::min(smallest, d.vertices.size());
    largest = std::max(largest, d.vertices.size());
    EXPECT_GE(d.vertices.size(), 4u);
    EXPECT_FALSE(d.elements.empty());
  }
  EXPECT_NEAR(msum, m.sum(), 1e-12 * m.sum());
  std::printf("  [%s k=%d] n=%d tets=%d: domain sizes %zu..%zu, %zu coupling tets, %zu "
              "interfaces; seed 8 %s\n",
              rel.c_str(), count, mesh->vertex_count(), mesh->tet_count(), smallest, largest,
              a.coupling_elements.size(), a.interfaces.size(),
              a.domain_of_vertex == c.domain_of_vertex ? "identical" : "differs");
}

TEST(PartitionMetis, Armadillo4kInto4) { check_metis("armadillo_pbd_4k/armadillo_4k.node", 4); }
TEST(PartitionMetis, Armadillo4kInto11) { check_metis("armadillo_pbd_4k/armadillo_4k.node", 11); }
TEST(PartitionMetis, Beam3Into3) { check_metis("beam3_tet/beam3_tet.veg", 3); }

// METIS leaves vertices all of whose tets are coupling tets (armadillo_101k in 11: 4 of them);
// the partition moves each to a neighbouring domain where one of its tets becomes an own
// element. A vertex none of whose tets has its other three vertices in one domain can stay
// stranded (1 on this coarse 4K mesh in 4 domains); multi-vertex pieces are METIS's own and are
// only warned about.
TEST(PartitionMetis, NoVertexIsLeftWithoutOwnElements) {
  const auto path = test::shared_mesh_path("armadillo_pbd_4k/armadillo_4k.node");
  if (!path) GTEST_SKIP() << "armadillo_pbd_4k/armadillo_4k.node not found";
  Warnings lw;
  auto mesh = load_tet_mesh(*path, lw);
  ASSERT_TRUE(mesh.ok());
  const VecX m = compute_lumped_masses(*mesh, kDensity);
  for (int count : {4, 11}) {
    PartitionSettings s;
    s.method = PartitionMethod::Metis;
    s.count = count;
    Warnings w;
    auto r = compute_partition(*mesh, m, {}, s, w);
    ASSERT_TRUE(r.ok()) << r.error().to_string();
    std::vector<char> has_own(mesh->vertex_count(), 0);
    for (const auto& d : r->domains)
      for (int t : d.elements)
        for (int v : mesh->tets[t]) has_own[v] = 1;
    int stranded = 0;
    for (char c : has_own) stranded += c ? 0 : 1;
    EXPECT_LE(stranded, 1) << count << " domains";
    std::printf("  %d domains: %d stranded vertices\n", count, stranded);
    for (const auto& x : w) std::printf("  %d domains: %s\n", count, x.c_str());
  }
}

TEST(PartitionMetis, Armadillo101kBakeTime) {
  const auto path = test::shared_mesh_path("armadillo_101k/armadillo_101k.node");
  if (!path) GTEST_SKIP() << "armadillo_101k/armadillo_101k.node not found";
  Warnings lw;
  auto mesh = load_tet_mesh(*path, lw);
  ASSERT_TRUE(mesh.ok()) << mesh.error().to_string();
  const VecX m = compute_lumped_masses(*mesh, kDensity);
  PartitionSettings s;
  s.method = PartitionMethod::Metis;
  s.count = 11;
  Warnings w;
  const auto t0 = std::chrono::steady_clock::now();
  auto r = compute_partition(*mesh, m, {}, s, w);
  const auto t1 = std::chrono::steady_clock::now();
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  expect_consistent(*mesh, *r);
  for (const auto& x : w) std::printf("  warning: %s\n", x.c_str());
  std::printf("  armadillo_101k (n=%d, %d tets) into 11 domains: %.1f ms, %zu coupling tets, "
              "%zu interfaces\n",
              mesh->vertex_count(), mesh->tet_count(),
              std::chrono::duration<double, std::milli>(t1 - t0).count(),
              r->coupling_elements.size(), r->interfaces.size());
}

// ---- PLY export ------------------------------------------------------------------------------

TEST(Partition, PlyExportHeaderMatchesMesh) {
  const TetMesh mesh = box();
  Warnings w;
  const PartitionData p = expect_partition(mesh, planes({Eigen::Vector4d(1, 0, 0, 0.5)}), w);
  const std::string path = (fs::path(test::scratch_dir("partition")) / "box.ply").string();
  fs::remove(path);
  const Status st = export_partition_ply(mesh, p, path);
  ASSERT_TRUE(st.ok()) << st.error().to_string();
  EXPECT_FALSE(fs::exists(temporary_path_for(path)));
  std::ifstream in(path);
  std::string line;
  ASSERT_TRUE(std::getline(in, line));
  EXPECT_EQ(line, "ply");
  long vertices = -1, faces = -1;
  while (std::getline(in, line) && line != "end_header") {
    std::sscanf(line.c_str(), "element vertex %ld", &vertices);
    std::sscanf(line.c_str(), "element face %ld", &faces);
  }
  ASSERT_EQ(line, "end_header");
  // Boundary triangles of a 20×4×4 box: 2 per boundary cell face.
  const long expected_faces = 2 * 2 * (20 * 4 + 4 * 4 + 20 * 4);
  EXPECT_EQ(vertices, mesh.vertex_count());
  EXPECT_EQ(faces, expected_faces);
  std::set<std::array<int, 3>> colours[2];
  for (long v = 0; v < vertices; ++v) {
    ASSERT_TRUE(std::getline(in, line));
    double x, y, z;
    int r, g, b;
    ASSERT_EQ(std::sscanf(line.c_str(), "%lf %lf %lf %d %d %d", &x, &y, &z, &r, &g, &b), 6) << line;
    EXPECT_EQ(x, mesh.rest_positions(0, v));
    colours[p.domain_of_vertex[v]].insert({r, g, b});
  }
  ASSERT_EQ(colours[0].size(), 1u);
  ASSERT_EQ(colours[1].size(), 1u);
  EXPECT_NE(*colours[0].begin(), *colours[1].begin());
  // Faces: triangles of valid vertices, outward (the normal points away from the box centre).
  long read = 0;
  while (std::getline(in, line)) {
    int k, a, b, c;
    ASSERT_EQ(std::sscanf(line.c_str(), "%d %d %d %d", &k, &a, &b, &c), 4) << line;
    ASSERT_EQ(k, 3);
    const Vec3 xa = mesh.rest_positions.col(a), xb = mesh.rest_positions.col(b),
               xc = mesh.rest_positions.col(c);
    const Vec3 nrm = (xb - xa).cross(xc - xa);
    EXPECT_GT(nrm.dot((xa + xb + xc) / 3 - Vec3(0.5, 0.1, 0.1)), 0.0) << line;
    ++read;
  }
  EXPECT_EQ(read, expected_faces);
}

}  // namespace
}  // namespace quilt
