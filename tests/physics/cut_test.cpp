// Cutting inside a full-space domain (paper §7, Fig. 9c; issue 17): the paper's clamped beam in
// two subspace domains with a full-space layer x ∈ [0.45, 0.55], cut through the layer at
// t = 0.5 s. Checked against what must hold whatever the model: the cut itself keeps mass and
// momenta; afterwards nothing acts across it, so the free half's momentum changes by its weight
// alone (its centre of mass falls at g) while the clamped half springs back; the surface gains
// exactly the parted faces; cuts that would part a subspace domain are refused.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numeric>

#include "quilt/components/contact.hpp"
#include "quilt/components/fem_model.hpp"
#include "quilt/components/partition.hpp"
#include "quilt/components/render_surface.hpp"
#include "quilt/components/tet_mesh.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "tests/support/domain_scenes.hpp"

namespace quilt {
namespace {

SceneDesc layered_beam_scene(int bodies = 1) {
  test::BeamSpec spec = test::default_beam();
  SceneDesc scene = test::make_beam_scene(spec);
  scene.bodies[0].partition.full_space_boxes = {{Vec3(0.45 - 1e-9, -1, -1), Vec3(0.55 + 1e-9, 1, 1)}};
  for (int b = 1; b < bodies; ++b) {
    BodyDesc other = scene.bodies[0];
    other.name = "beam" + std::to_string(b);
    other.initial.translation = Vec3(0, 0.5 * b, 0);
    for (auto& pin : other.pins) pin.box_min.y() += 0.5 * b, pin.box_max.y() += 0.5 * b;
    for (auto& [lo, hi] : other.partition.full_space_boxes) lo.y() += 0.5 * b, hi.y() += 0.5 * b;
    for (auto& pr : other.probes) pr.point.y() += 0.5 * b;
    scene.bodies.push_back(other);
  }
  return scene;
}

// Vertices of the connected piece holding vertex `seed` (through tets).
std::vector<char> piece_of(const TetMesh& mesh, int seed) {
  const int n = mesh.vertex_count();
  std::vector<int> parent(n);
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[x] != x) x = parent[x] = parent[parent[x]];
    return x;
  };
  for (const auto& t : mesh.tets)
    for (int a = 1; a < 4; ++a) parent[find(t[a])] = find(t[0]);
  std::vector<char> in(n, 0);
  for (int v = 0; v < n; ++v) in[v] = find(v) == find(seed);
  return in;
}

struct PieceMotion {
  double mass = 0.0;
  Vec3 com = Vec3::Zero(), momentum = Vec3::Zero();
};

PieceMotion motion_of(World& w, BodyId b, const std::vector<char>& in) {
  const VecX& m = w.registry().get<FemModel>(w.entity(b)).vertex_mass;
  const Mat3X x = w.positions(b), v = w.velocities(b);
  PieceMotion p;
  for (int k = 0; k < static_cast<int>(in.size()); ++k)
    if (in[k]) {
      p.mass += m[k];
      p.com += m[k] * x.col(k);
      p.momentum += m[k] * v.col(k);
    }
  p.com /= p.mass;
  return p;
}

TEST(Cut, ClampedBeamCutThroughItsLayerDropsTheTipHalf) {
  auto w = test::make_world(layered_beam_scene());
  ASSERT_TRUE(w);
  const double h = w->settings().dt;
  const Vec3 g = w->settings().gravity;
  for (int s = 0; s < 45; ++s) ASSERT_TRUE(w->step().ok());  // t = 0.5 s
  const int n0 = w->vertex_count(0);
  const std::size_t triangles0 = w->surface(0).triangles.size();
  const Vec3 P0 = test::linear_momentum(*w), L0 = test::angular_momentum(*w);
  const double mass0 = w->mass(0);
  const Mat3X x_before = w->positions(0);
  const int tip = test::nearest_vertex(*w, Vec3(1.0, 0.05, 0.05));
  const double sag_before = -(x_before.col(tip).z() - w->registry().get<TetMesh>(w->entity(0)).rest_positions.col(tip).z());

  // The plane x = 0.5 (rest) through the layer's middle, where the beam is now.
  const Vec3 mid = x_before.col(test::nearest_vertex(*w, Vec3(0.5, 0.05, 0.05)));
  auto cut = w->cut(0, mid, Vec3(1, 0, 0));
  ASSERT_TRUE(cut.ok()) << cut.error().to_string();
  std::printf("cut: %d faces parted, %d vertex copies, pieces", cut->separated_faces, cut->new_vertices);
  for (int p : cut->pieces) std::printf(" %d", p);
  std::printf("\n");
  EXPECT_TRUE(cut->warning.empty()) << cut->warning;
  EXPECT_EQ(cut->separated_faces, 2 * 4 * 4);  // two triangles per cell face of the 4 × 4 section
  EXPECT_EQ(cut->new_vertices, 5 * 5);         // the section's 5 × 5 vertices are doubled
  ASSERT_EQ(cut->pieces.size(), 2u);
  EXPECT_EQ(w->vertex_count(0), n0 + cut->new_vertices);
  EXPECT_EQ(w->surface(0).triangles.size(), triangles0 + 2 * cut->separated_faces);
  // The cut itself: mass, momentum and angular momentum unchanged.
  EXPECT_NEAR(w->mass(0), mass0, 1e-12 * mass0);
  EXPECT_LT((test::linear_momentum(*w) - P0).norm(), 1e-12 * std::max(P0.norm(), mass0 * 1e-3));
  EXPECT_LT((test::angular_momentum(*w) - L0).norm(), 1e-12 * std::max(L0.norm(), mass0 * 1e-3));
  // Old vertex ids name the same vertices.
  const Mat3X x_after = w->positions(0);
  EXPECT_LT((x_after.leftCols(n0) - x_before).cwiseAbs().maxCoeff(), 1e-12);

  // The free half: its momentum changes by m g h a step, to round-off; its centre of mass falls at g.
  const std::vector<char> free_half = piece_of(w->registry().get<TetMesh>(w->entity(0)), tip);
  PieceMotion last = motion_of(*w, 0, free_half);
  double worst_dp = 0.0, worst_acc = 0.0;
  Vec3 prev_com = last.com - h * last.momentum / last.mass;  // unused until two steps are known
  for (int s = 0; s < 45; ++s) {
    const StepStatus st = w->step();
    ASSERT_TRUE(st.ok()) << "step " << s << " after the cut: " << st.message;
    const PieceMotion now = motion_of(*w, 0, free_half);
    worst_dp = std::max(worst_dp, (now.momentum - last.momentum - now.mass * h * g).norm());
    if (s > 0) worst_acc = std::max(worst_acc, ((now.com - 2 * last.com + prev_com) / (h * h) - g).norm());
    prev_com = last.com;
    last = now;
  }
  std::printf("free half (%.3f kg): max |ΔP − m g h| = %.2e N·s a step (m g h = %.2e), max |a_com − g| = %.2e m/s²\n",
              last.mass, worst_dp, last.mass * g.norm() * h, worst_acc);
  EXPECT_LT(worst_dp, 1e-9 * last.mass * g.norm() * h);
  EXPECT_LT(worst_acc, 1e-9 * g.norm());

  // The clamped half springs back: the vertex at the cut, on the clamped side, rises above where it was.
  const int root_cut = test::nearest_vertex(*w, Vec3(0.45, 0.05, 0.05));
  const Mat3X x_end = w->positions(0);
  std::printf("clamped half at x = 0.45: z %.5f m before the cut, %.5f m 0.5 s after; tip sag before the cut %.4f m\n",
              x_before.col(root_cut).z(), x_end.col(root_cut).z(), sag_before);
  EXPECT_GT(x_end.col(root_cut).z(), x_before.col(root_cut).z());
  EXPECT_LT(x_end.col(tip).z(), x_before.col(tip).z() - 1.0);  // g t²/2 = 1.23 m in 0.5 s
}

// Two cuts through the layer leave a slice of full-space vertices only: it keeps simulating
// and, with nothing holding it, its centre of mass falls at g.
TEST(Cut, ASliceOfFullSpaceVerticesAloneFallsFreely) {
  SceneDesc scene = test::make_beam_scene(test::default_beam());
  scene.bodies[0].partition.full_space_boxes = {{Vec3(0.40 - 1e-9, -1, -1), Vec3(0.60 + 1e-9, 1, 1)}};
  auto w = test::make_world(scene);
  ASSERT_TRUE(w);
  for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
  for (double x : {0.45, 0.55}) {
    const Vec3 at = w->positions(0).col(test::nearest_vertex(*w, Vec3(x, 0.05, 0.05)));
    auto cut = w->cut(0, at, Vec3(1, 0, 0));
    ASSERT_TRUE(cut.ok()) << cut.error().to_string();
  }
  ASSERT_EQ(w->cut_log().size(), 2u);
  EXPECT_EQ(w->cut_log().back().result.pieces.size(), 3u);
  const std::vector<char> slice = piece_of(w->registry().get<TetMesh>(w->entity(0)), test::nearest_vertex(*w, Vec3(0.5, 0.05, 0.05)));
  const PartitionData& part = *w->registry().get<Partition>(w->entity(0)).data;
  for (int v = 0; v < static_cast<int>(slice.size()); ++v)
    if (slice[v]) ASSERT_TRUE(part.domains[part.domain_of_vertex[v]].full_space) << v;
  const double h = w->settings().dt;
  const Vec3 g = w->settings().gravity;
  PieceMotion a = motion_of(*w, 0, slice), b = a;
  double worst = 0.0;
  for (int s = 0; s < 20; ++s) {
    ASSERT_TRUE(w->step().ok());
    const PieceMotion c = motion_of(*w, 0, slice);
    if (s > 0) worst = std::max(worst, ((c.com - 2 * b.com + a.com) / (h * h) - g).norm());
    a = b, b = c;
  }
  EXPECT_LT(worst, 1e-9 * g.norm());
}

TEST(Cut, RefusedInASubspaceDomainOrAcrossOneAndWarnsWhenItPartsNothing) {
  auto w = test::make_world(layered_beam_scene());
  ASSERT_TRUE(w);
  for (int s = 0; s < 5; ++s) ASSERT_TRUE(w->step().ok());
  const int n0 = w->vertex_count(0);
  auto inside_subspace = w->cut(0, Vec3(0.25, 0.05, 0.05), Vec3(1, 0, 0));
  ASSERT_FALSE(inside_subspace.ok());
  EXPECT_NE(inside_subspace.error().to_string().find("domain 0"), std::string::npos) << inside_subspace.error().to_string();
  // Tilted so the plane leaves the layer within the beam: it would part tets of both subspace domains.
  auto across = w->cut(0, Vec3(0.5, 0.05, 0.05), Vec3(1, 0, 3));
  ASSERT_FALSE(across.ok());
  EXPECT_NE(across.error().to_string().find("subspace domain"), std::string::npos) << across.error().to_string();
  // The same tilt in a small disc stays inside the layer: allowed.
  auto nothing = w->cut(0, Vec3(0.5, 0.05, 0.05), Vec3(1, 0, 0), 1e-6);
  ASSERT_TRUE(nothing.ok()) << nothing.error().to_string();
  EXPECT_EQ(nothing->separated_faces, 0);
  EXPECT_FALSE(nothing->warning.empty());
  EXPECT_EQ(w->vertex_count(0), n0);
  auto bad = w->cut(0, Vec3(0.5, 0.05, 0.05), Vec3::Zero());
  EXPECT_FALSE(bad.ok());
  for (int s = 0; s < 5; ++s) ASSERT_TRUE(w->step().ok());

  // A full-space domain inside subspace domain 1: parting it would leave domain 1 in two pieces.
  SceneDesc inner = test::make_beam_scene(test::default_beam());
  inner.bodies[0].partition.full_space_boxes = {{Vec3(0.7 - 1e-9, -1, -1), Vec3(0.8 + 1e-9, 1, 1)}};
  auto w2 = test::make_world(inner);
  ASSERT_TRUE(w2);
  auto splits = w2->cut(0, Vec3(0.75, 0.05, 0.05), Vec3(1, 0, 0));
  ASSERT_FALSE(splits.ok());
  EXPECT_NE(splits.error().to_string().find("subspace domain 1 in two pieces"), std::string::npos) << splits.error().to_string();
  EXPECT_EQ(w2->vertex_count(0), n0);
}

TEST(Cut, TwoBodiesCutAtTheSameStepBothDropTheirTips) {
  auto w = test::make_world(layered_beam_scene(2));
  ASSERT_TRUE(w);
  for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
  std::vector<double> tip_z0;
  for (BodyId b : w->body_ids()) {
    const Mat3X x = w->positions(b);
    const Vec3 y = Vec3(0, 0.5 * (b == w->body_ids()[0] ? 0 : 1), 0);
    const int mid = [&] {
      int best = 0;
      (w->registry().get<TetMesh>(w->entity(b)).rest_positions.colwise() - (Vec3(0.5, 0.05, 0.05) + y)).colwise().squaredNorm().minCoeff(&best);
      return best;
    }();
    auto cut = w->cut(b, x.col(mid), Vec3(1, 0, 0));
    ASSERT_TRUE(cut.ok()) << cut.error().to_string();
    EXPECT_EQ(cut->pieces.size(), 2u);
  }
  const auto before = w->probe_samples();
  for (int s = 0; s < 30; ++s) ASSERT_TRUE(w->step().ok());
  const auto after = w->probe_samples();
  ASSERT_EQ(before.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) EXPECT_LT(after[i].position.z(), before[i].position.z() - 0.3);
}

// [[events]] action = "cut" is World::cut at the start of the first step at or after its time.
TEST(Cut, SceneEventIsTheSameCutAtItsTime) {
  const std::string scene = R"(
[simulation]
dt = 0.01
[[body]]
name = "bar"
mesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2] }
method = "multidomain"
modes = 6
[body.domains]
method = "planes"
planes = [[1, 0, 0, 0.2]]
[[body.full_space]]
box = [[0.149, -1, -1], [0.251, 1, 1]]
[[body.pins]]
box = [[-0.001, -1, -1], [0.001, 1, 1]]
)";
  const std::string event = "[[events]]\ntime = 0.1\naction = \"cut\"\nbody = \"bar\"\npoint = [0.2, 0.05, 0.04]\nnormal = [1, 0, 0]\n";
  auto a = test::world_from_toml(scene + event, "cut/event");
  auto b = test::world_from_toml(scene, "cut/api");
  ASSERT_TRUE(a && b);
  for (int s = 0; s < 20; ++s) {
    if (s == 10) {
      ASSERT_TRUE(a->cut_log().empty());
      auto r = b->cut(0, Vec3(0.2, 0.05, 0.04), Vec3(1, 0, 0));
      ASSERT_TRUE(r.ok()) << r.error().to_string();
    }
    ASSERT_TRUE(a->step().ok());
    ASSERT_TRUE(b->step().ok());
  }
  ASSERT_EQ(a->cut_log().size(), 1u);
  EXPECT_EQ(a->cut_log()[0].step, 10);
  EXPECT_EQ(a->vertex_count(0), b->vertex_count(0));
  EXPECT_TRUE((a->positions(0).array() == b->positions(0).array()).all());
  // A refused event fails its step, naming the event, and the run can go on without it.
  auto c = test::world_from_toml(scene + "[[events]]\ntime = 0.05\naction = \"cut\"\nbody = \"bar\"\n"
                                         "point = [0.05, 0.05, 0.05]\nnormal = [1, 0, 0]\n", "cut/refused");
  ASSERT_TRUE(c);
  StepStatus st;
  for (int s = 0; s < 6 && st.ok(); ++s) st = c->step();
  EXPECT_TRUE(st.has(StepFlag::EventRefused));
  EXPECT_NE(st.message.find("[[events]] cut of 'bar'"), std::string::npos) << st.message;
  EXPECT_TRUE(c->step().ok());
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// A beam held at its middle by an attachment to a static box, with the full-space layer
// x ∈ [0.45, 0.55] there, is cut at x = 0.5 through the attached vertices: each split vertex's
// copies stay attached to the same anchor, sharing its spring by mass (the total kept), so
// both halves go on hanging from the box. Before, the copies were left free, and the half that
// held them dropped away.
TEST(Cut, AttachedVerticesCutApartStayAttachedOnBothSides) {
  test::BeamSpec spec = test::default_beam();
  spec.clamped = false;
  spec.dt = 1.0 / 60.0;
  spec.damping.alpha = 2.0;
  SceneDesc scene = test::make_beam_scene(spec);
  BodyDesc& b = scene.bodies[0];
  b.partition.full_space_boxes = {{Vec3(0.45 - 1e-9, -1, -1), Vec3(0.55 + 1e-9, 1, 1)}};
  b.contact_enabled = false;
  b.attachments.push_back(AttachmentDesc{Vec3(0.5 - 1e-6, -1, -1), Vec3(0.5 + 1e-6, 1, 1), "holder", 0.0, 1.0});
  RigidDesc holder;
  holder.name = "holder";
  holder.shape = RigidShape::Box;
  holder.half_extents = Vec3(0.01, 0.2, 0.2);
  holder.position = Vec3(0.5, 0.05, 0.05);
  scene.rigids.push_back(holder);
  auto w = test::make_world(scene);
  ASSERT_TRUE(w);
  for (int s = 0; s < 30; ++s) ASSERT_TRUE(w->step().ok());
  const ContactProxies& before = w->registry().get<ContactProxies>(w->entity(0));
  const std::size_t held = before.attached.size();
  ASSERT_EQ(held, 25u);  // the 5 × 5 section at x = 0.5
  double k_before = 0.0;
  for (const AttachedVertex& av : before.attached) k_before += av.stiffness;

  auto cut = w->cut(0, w->positions(0).col(test::nearest_vertex(*w, Vec3(0.5, 0.05, 0.05))), Vec3(1, 0, 0));
  ASSERT_TRUE(cut.ok()) << cut.error().to_string();
  ASSERT_EQ(cut->pieces.size(), 2u);
  const ContactProxies& after = w->registry().get<ContactProxies>(w->entity(0));
  EXPECT_EQ(after.attached.size(), held + static_cast<std::size_t>(cut->new_vertices));
  double k_after = 0.0;
  for (const AttachedVertex& av : after.attached) k_after += av.stiffness;
  EXPECT_NEAR(k_after, k_before, 1e-12 * k_before);

  // Both halves keep hanging: after 60 more steps (1 s, free fall would be 4.9 m) each half's
  // centre of mass is within a few centimetres of where it was.
  const TetMesh& mesh = w->registry().get<TetMesh>(w->entity(0));
  const std::vector<char> left = piece_of(mesh, test::nearest_vertex(*w, Vec3(0.0, 0.05, 0.05)));
  const std::vector<char> right = piece_of(mesh, test::nearest_vertex(*w, Vec3(1.0, 0.05, 0.05)));
  const double z_left = motion_of(*w, 0, left).com.z(), z_right = motion_of(*w, 0, right).com.z();
  for (int s = 0; s < 60; ++s) ASSERT_TRUE(w->step().ok()) << "step " << s;
  const double drop_left = z_left - motion_of(*w, 0, left).com.z();
  const double drop_right = z_right - motion_of(*w, 0, right).com.z();
  std::printf("after the cut: the halves' centres dropped %.3g and %.3g m in 1 s\n", drop_left, drop_right);
  EXPECT_LT(std::abs(drop_left), 0.05);
  EXPECT_LT(std::abs(drop_right), 0.05);
}

}  // namespace
}  // namespace quilt
