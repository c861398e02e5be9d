// Tests for RigidWorld (engine/contact/rigid_world): Bullet dynamics against closed-form
// motion, point queries against hand-computed distances and Bullet's own GJK, forces against
// momentum balance, and errors for bad input.
#include <gtest/gtest.h>

#include <btBulletCollisionCommon.h>
#include <BulletCollision/NarrowPhaseCollision/btGjkEpaPenetrationDepthSolver.h>
#include <BulletCollision/NarrowPhaseCollision/btGjkPairDetector.h>
#include <BulletCollision/NarrowPhaseCollision/btPointCollector.h>
#include <BulletCollision/NarrowPhaseCollision/btVoronoiSimplexSolver.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>
#include <string>

#include "quilt/engine/contact/rigid_world.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

namespace fs = std::filesystem;
constexpr double kPi = std::numbers::pi;

Mat3 rot_deg(const Vec3& d) {  // R = Rz·Ry·Rx, as RigidDesc documents
  const double k = kPi / 180;
  return (Eigen::AngleAxisd(d.z() * k, Vec3::UnitZ()) *
          Eigen::AngleAxisd(d.y() * k, Vec3::UnitY()) * Eigen::AngleAxisd(d.x() * k, Vec3::UnitX()))
      .toRotationMatrix();
}

RigidDesc plane(const std::string& name, const Vec3& n, double offset) {
  RigidDesc d;
  d.name = name, d.shape = RigidShape::Plane, d.normal = n, d.offset = offset;
  return d;
}
RigidDesc box(const std::string& name, const Vec3& half, const Vec3& pos, const Vec3& rot,
              double mass) {
  RigidDesc d;
  d.name = name, d.shape = RigidShape::Box, d.half_extents = half, d.position = pos;
  d.rotation_deg = rot, d.mass = mass;
  return d;
}
RigidDesc sphere(const std::string& name, double r, const Vec3& pos, double mass) {
  RigidDesc d;
  d.name = name, d.shape = RigidShape::Sphere, d.radius = r, d.position = pos, d.mass = mass;
  return d;
}
RigidDesc capsule(const std::string& name, double r, double h, const Vec3& pos, const Vec3& rot,
                  double mass) {
  RigidDesc d;
  d.name = name, d.shape = RigidShape::Capsule, d.radius = r, d.height = h, d.position = pos;
  d.rotation_deg = rot, d.mass = mass;
  return d;
}

RigidWorld make(const std::vector<RigidDesc>& bodies, const Vec3& g = Vec3(0, 0, -9.81)) {
  Warnings w;
  auto r = RigidWorld::create(bodies, g, w);
  EXPECT_TRUE(r.ok()) << (r.ok() ? "" : r.error().to_string());
  EXPECT_TRUE(w.empty()) << w.front();
  return std::move(r).value();
}

std::string create_error(const std::vector<RigidDesc>& bodies) {
  Warnings w;
  auto r = RigidWorld::create(bodies, Vec3(0, 0, -9.81), w);
  EXPECT_FALSE(r.ok());
  return r.ok() ? "" : r.error().to_string();
}

/// Contacts of a single point, keyed by body.
std::vector<PointContact> query_one(const RigidWorld& w, const Vec3& p, double margin) {
  Mat3X pts(3, 1);
  pts.col(0) = p;
  std::vector<PointContact> out;
  w.query_points(pts, margin, out);
  return out;
}

/// Box signed distance written as sd = |max(d, 0)| + min(max_i d_i, 0), d = |q| − h (a
/// different formulation from the library's), with its gradient.
double box_sdf(const Vec3& q, const Vec3& h, Vec3* grad = nullptr) {
  const Vec3 d = q.cwiseAbs() - h;
  const Vec3 out = d.cwiseMax(0.0);
  int k = 0;
  const double dmax = d.maxCoeff(&k);
  if (grad) {
    if (dmax > 0)
      *grad = (out.array() * q.array().sign()).matrix().normalized();
    else
      *grad = (q[k] >= 0 ? 1.0 : -1.0) * Vec3::Unit(k);
  }
  return out.norm() + std::min(dmax, 0.0);
}

/// True if the box distance's nearest feature is ambiguous within `tol` (the medial
/// surface), where the normal is not unique.
bool near_box_medial(const Vec3& q, const Vec3& h, double tol) {
  Vec3 d = q.cwiseAbs() - h;
  if (d.maxCoeff() > 0) return false;
  std::sort(d.data(), d.data() + 3);
  return d[2] - d[1] < tol;
}

// ---- dynamics -----------------------------------------------------------------------------

TEST(RigidWorld, FreeFallIsSymplecticEulerThenRestsOnPlane) {
  const double r = 0.25, z0 = 3.0, g = 9.81, dt = 1.0 / 240.0;
  RigidWorld w =
      make({plane("floor", Vec3::UnitZ(), 0.0), sphere("ball", r, Vec3(0.3, -0.2, z0), 2.0)});
  const int ball = w.find("ball");
  ASSERT_EQ(ball, 1);
  EXPECT_TRUE(w.is_dynamic(ball));
  EXPECT_FALSE(w.is_dynamic(0));
  int n = 0;
  for (;; ++n) {
    // v_{n} = −g n dt and z_{n} = z0 − g dt² n(n+1)/2: velocity first, then position.
    const double z_next = z0 - g * dt * dt * (n + 1) * (n + 2) / 2;
    if (z_next - r < 0.05) break;  // stay clear of Bullet's contact threshold
    w.step(dt);
    const RigidPose p = w.pose(ball);
    ASSERT_NEAR(p.position.z(), z_next, 1e-9) << "step " << n + 1;
    ASSERT_NEAR(p.velocity.z(), -g * dt * (n + 1), 1e-9);
    ASSERT_EQ(p.position.x(), 0.3);
    ASSERT_EQ(p.position.y(), -0.2);
  }
  EXPECT_GT(n, 100);
  for (int i = 0; i < 4 * 240; ++i) w.step(dt);
  const RigidPose p = w.pose(ball);
  EXPECT_NEAR(p.position.z(), r, 0.01 * r);
  EXPECT_LT(p.velocity.norm(), 1e-3);
}

TEST(RigidWorld, BoxSlidesToRestWithCoulombFriction) {
  // Bullet multiplies the two bodies' coefficients: μ = 0.5 · 0.8 = 0.4. A box sliding at v0
  // stops after v0² / (2 μ g).
  const double g = 9.81, v0 = 2.0, dt = 1.0 / 240.0;
  RigidDesc floor = plane("floor", Vec3::UnitZ(), 0.0);
  floor.friction = 0.8;
  RigidDesc b = box("crate", Vec3(0.2, 0.15, 0.05), Vec3(0, 0, 0.05), Vec3::Zero(), 3.0);
  b.friction = 0.5;
  b.velocity = Vec3(v0, 0, 0);
  RigidWorld w = make({floor, b});
  for (int i = 0; i < 2 * 240; ++i) w.step(dt);
  const RigidPose p = w.pose(1);
  const double expected = v0 * v0 / (2 * 0.4 * g);
  EXPECT_NEAR(p.position.x(), expected, 0.03 * expected);
  EXPECT_NEAR(p.position.y(), 0.0, 0.01 * expected);  // Bullet adds contact points one by one
  EXPECT_NEAR(p.position.z(), 0.05, 0.01 * 0.05);     // resting on the true box face
  EXPECT_LT(p.velocity.norm(), 1e-3);
}

TEST(RigidWorld, BallBouncesWithCombinedRestitution) {
  // Bullet multiplies restitutions: e = 0.9 · 1.0, so the ball leaves at e times its impact
  // speed (Bullet's: the speed at the start of the step) and rises about e² as high. Bullet finds
  // contacts before they touch and then subtracts gap/dt from the rebound speed, so the drop is
  // chosen to close the gap exactly at the end of step N: h0 = g dt² N(N+1)/2 (the symplectic-Euler
  // fall).
  const double r = 0.1, g = 9.81, dt = 1.0 / 480.0;
  const int n_fall = 200;
  const double h0 = g * dt * dt * n_fall * (n_fall + 1) / 2;
  RigidDesc floor = plane("floor", Vec3::UnitZ(), 0.0);
  floor.restitution = 1.0;
  RigidDesc ball = sphere("ball", r, Vec3(0, 0, r + h0), 1.0);
  ball.restitution = 0.9;
  RigidWorld w = make({floor, ball});
  bool bounced = false;
  double apex = 0.0, impact = 0.0, rebound = 0.0;
  for (int i = 0; i < 3 * 480; ++i) {
    const double before = w.pose(1).velocity.z();
    w.step(dt);
    const RigidPose p = w.pose(1);
    if (!bounced && p.velocity.z() > 0) bounced = true, impact = -before, rebound = p.velocity.z();
    if (bounced && p.velocity.z() < 0) {
      apex = p.position.z() - r;
      break;
    }
  }
  ASSERT_TRUE(bounced);
  EXPECT_NEAR(rebound, 0.9 * impact, 1e-6 * impact);
  EXPECT_NEAR(apex, 0.81 * h0, 0.02 * h0);
}

TEST(RigidWorld, CentralForceChangesLinearMomentumByImpulse) {
  RigidWorld w =
      make({box("b", Vec3(0.3, 0.2, 0.1), Vec3(1, 2, 3), Vec3(10, 20, 30), 2.5)}, Vec3::Zero());
  const Vec3 f(3, -1, 2);
  const double dt = 0.01;
  const Vec3 p0 = w.linear_momentum();
  w.apply_force(0, f, w.pose(0).position);
  w.apply_force(0, f, w.pose(0).position);  // forces accumulate
  w.step(dt);
  EXPECT_LT((w.linear_momentum() - p0 - 2 * f * dt).norm(), 1e-13);
  EXPECT_LT(w.pose(0).angular_velocity.norm(), 1e-15);
  // Cleared after the step: the next step keeps the momentum.
  const Vec3 p1 = w.linear_momentum();
  w.step(dt);
  EXPECT_LT((w.linear_momentum() - p1).norm(), 1e-15);
}

TEST(RigidWorld, OffCentreForceChangesAngularMomentumByTorqueImpulse) {
  const Vec3 half(0.3, 0.2, 0.1), rot(10, 20, 30);
  const double m = 2.5, dt = 0.01;
  RigidWorld w = make({box("b", half, Vec3(1, 2, 3), rot, m)}, Vec3::Zero());
  const Mat3 r = rot_deg(rot);
  const Vec3 arm = r * Vec3(0.3, -0.1, 0.05), f(3, -1, 2);
  const Vec3 x0 = w.pose(0).position, at = x0 + arm;
  const Vec3 l0 = w.angular_momentum();
  w.apply_force(0, f, at);
  w.step(dt);
  const RigidPose p = w.pose(0);
  // Spin angular momentum with the solid box's inertia, m/3 (b² + c²) ..., in the world frame.
  const Vec3 s = half.cwiseAbs2();
  const Mat3 body = (m / 3 * Vec3(s.y() + s.z(), s.x() + s.z(), s.x() + s.y())).asDiagonal();
  // ω_{n+1} = I_n⁻¹ τ dt with the inertia at the start of the step (ω_n = 0, so Bullet's
  // gyroscopic term vanishes).
  const Vec3 spin = r * body * r.transpose() * p.angular_velocity;
  const Vec3 impulse = arm.cross(f) * dt;
  EXPECT_LT((spin - impulse).norm(), 1e-12 * impulse.norm());
  // About the origin: x_{n+1} × m v_{n+1} = x_n × F dt (x_{n+1} = x_n + v_{n+1} dt), plus the
  // spin carried by the rotated inertia.
  EXPECT_LT((p.position.cross(m * p.velocity) - x0.cross(f) * dt).norm(), 1e-14);
  const Mat3 rn = p.orientation.toRotationMatrix();
  const Vec3 l1 =
      p.position.cross(m * p.velocity) + rn * body * rn.transpose() * p.angular_velocity;
  EXPECT_LT((w.angular_momentum() - l0 - l1).norm(), 1e-12 * l1.norm());
  EXPECT_LT((w.angular_momentum() - l0 - at.cross(f) * dt).norm(), 1e-2 * impulse.norm());
  EXPECT_LT((p.velocity * m - f * dt).norm(), 1e-14);
}

// A pose read from one world and set in another gives the same basis bit for bit, so the two
// step alike: a tumbling box and a falling capsule, copied mid-flight, the capsule landing on a
// tilted plane after. (Copied while touching, Bullet's own contact state — its manifolds'
// warm-start impulses — is not in a pose: that stays a limit of restoring Bullet contacts.) Bullet
// integrates the basis as a matrix, and a basis → quaternion → basis trip changes its last bits
// (which a restored world then integrated on, apart from the original); each step now leaves
// every moving body on its quaternion's basis (RigidWorld::canonicalize_orientations).
TEST(RigidWorld, PoseCopiedToAnotherWorldStepsBitForBit) {
  const std::vector<RigidDesc> bodies = {plane("floor", Vec3(0.1, 0.0, 1.0).normalized(), 0.0),
                                         box("tumbler", Vec3(0.3, 0.2, 0.1), Vec3(0, 0, 3), Vec3(10, 20, 30), 2.0),
                                         capsule("rod", 0.05, 0.4, Vec3(1, 0, 2.0), Vec3(40, 0, 15), 1.0)};
  RigidWorld a = make(bodies), b = make(bodies);
  a.set_pose(1, {Vec3(0, 0, 3), Eigen::Quaterniond(Eigen::AngleAxisd(0.3, Vec3(1, 2, 3).normalized())), Vec3(0.5, 0, 0),
                 Vec3(3.0, -7.0, 11.0)});
  for (int s = 0; s < 40; ++s) a.step(0.01);
  int rotated = 0;
  for (int i = 1; i < 3; ++i) {
    const RigidPose p = a.pose(i);
    b.set_pose(i, p);
    rotated += std::abs(p.orientation.w()) < 0.999;
  }
  EXPECT_EQ(rotated, 2) << "both bodies have turned";
  for (int s = 0; s < 60; ++s) {
    a.step(0.01);
    b.step(0.01);
  }
  EXPECT_LT(a.pose(2).position.z(), 0.4) << "the rod has come down onto the plane";
  for (int i = 1; i < 3; ++i) {
    const RigidPose pa = a.pose(i), pb = b.pose(i);
    EXPECT_EQ(pa.position, pb.position) << bodies[i].name;
    EXPECT_EQ(pa.orientation.coeffs(), pb.orientation.coeffs()) << bodies[i].name;
    EXPECT_EQ(pa.velocity, pb.velocity) << bodies[i].name;
    EXPECT_EQ(pa.angular_velocity, pb.angular_velocity) << bodies[i].name;
  }
}

TEST(RigidWorld, RestingBodiesNeverSleep) {
  // Bullet puts bodies at rest for 2 s to sleep, and sleeping bodies ignore forces. On a
  // frictionless floor a push F for one step must still give exactly F·dt.
  RigidDesc floor = plane("floor", Vec3::UnitZ(), 0.0);
  floor.friction = 0.0;
  RigidDesc b = box("crate", Vec3(0.2, 0.15, 0.05), Vec3(0, 0, 0.05), Vec3::Zero(), 1.0);
  b.friction = 0.0;
  RigidWorld w = make({floor, b});
  const double dt = 1.0 / 240;
  for (int i = 0; i < 4 * 240; ++i) w.step(dt);
  const Vec3 p0 = w.linear_momentum();
  w.apply_force(1, Vec3(5, 0, 0), w.pose(1).position);
  w.step(dt);
  EXPECT_NEAR(w.linear_momentum().x() - p0.x(), 5 * dt, 1e-12);
}

TEST(RigidWorld, KineticEnergyUsesSolidInertia) {
  // Spinning bodies about principal axes: E = ½ I ω². The capsule's moments are integrated
  // here slice by slice (disk of radius a(z): ∫ρ² dA = π a⁴/2, ∫y² dA = π a⁴/4).
  const double m = 2.0, rad = 0.2, h = 0.6, om = 3.0;
  RigidDesc cz = capsule("cz", rad, h, Vec3(0, 0, 5), Vec3::Zero(), m);
  cz.angular_velocity = Vec3(0, 0, om);
  RigidDesc cx = capsule("cx", rad, h, Vec3(0, 0, -5), Vec3::Zero(), m);
  cx.angular_velocity = Vec3(om, 0, 0);
  RigidDesc bx = box("bx", Vec3(0.3, 0.2, 0.1), Vec3(5, 0, 0), Vec3::Zero(), m);
  bx.angular_velocity = Vec3(0, om, 0);
  bx.velocity = Vec3(1, 2, 0);
  const int n = 200000;
  double vol = 0, izz = 0, ixx = 0;
  const double zt = h / 2 + rad, dz = 2 * zt / n;
  for (int i = 0; i < n; ++i) {
    const double z = -zt + (i + 0.5) * dz, e = std::max(std::abs(z) - h / 2, 0.0);
    const double a2 = std::max(rad * rad - e * e, 0.0);
    vol += kPi * a2 * dz;
    izz += kPi * a2 * a2 / 2 * dz;
    ixx += (kPi * a2 * a2 / 4 + z * z * kPi * a2) * dz;
  }
  izz *= m / vol, ixx *= m / vol;
  const double ibox = m / 3 * (0.3 * 0.3 + 0.1 * 0.1);
  const double expected = 0.5 * (izz + ixx + ibox) * om * om + 0.5 * m * 5.0;
  RigidWorld w = make({cz, cx, bx}, Vec3::Zero());
  EXPECT_NEAR(w.kinetic_energy(), expected, 1e-6 * expected);
}

TEST(RigidWorld, ReplayFromSetPoseIsDeterministic) {
  RigidDesc b = box("crate", Vec3(0.2, 0.15, 0.05), Vec3(0, 0, 0.3), Vec3(5, 10, 0), 1.0);
  b.velocity = Vec3(1, 0.5, 0);
  b.angular_velocity = Vec3(0, 0, 2);
  RigidWorld w = make({plane("floor", Vec3::UnitZ(), 0.0), b});
  for (int i = 0; i < 60; ++i) w.step(1.0 / 240);
  const RigidPose saved = w.pose(1);
  std::vector<RigidPose> runs[2];
  for (auto& run : runs) {
    w.set_pose(1, saved);
    const RigidPose back = w.pose(1);
    EXPECT_LT((back.position - saved.position).norm(), 1e-15);
    EXPECT_LT(back.orientation.angularDistance(saved.orientation), 1e-12);
    EXPECT_EQ(back.velocity, saved.velocity);
    for (int i = 0; i < 120; ++i) {
      w.step(1.0 / 240);
      run.push_back(w.pose(1));
    }
  }
  for (size_t i = 0; i < runs[0].size(); ++i) {
    ASSERT_EQ(runs[0][i].position, runs[1][i].position) << i;
    ASSERT_EQ(runs[0][i].velocity, runs[1][i].velocity) << i;
  }
  EXPECT_NEAR(runs[0].back().position.z(), 0.05, 0.01 * 0.05);  // it landed flat
}

// ---- point queries ------------------------------------------------------------------------

void expect_contact(const std::vector<PointContact>& c, int rigid, double depth, const Vec3& normal,
                    const Vec3& rigid_point, double tol) {
  ASSERT_EQ(c.size(), 1u);
  EXPECT_EQ(c[0].point, 0);
  EXPECT_EQ(c[0].rigid, rigid);
  EXPECT_NEAR(c[0].depth, depth, tol);
  EXPECT_LT((c[0].normal - normal).norm(), tol) << c[0].normal.transpose();
  EXPECT_LT((c[0].rigid_point - rigid_point).norm(), tol) << c[0].rigid_point.transpose();
}

TEST(RigidWorld, QueryPlane) {
  const Vec3 n = Vec3(1, 2, 2) / 3;
  RigidWorld w = make({plane("floor", Vec3(1, 2, 2), 0.5)});  // normalised by create
  EXPECT_LT((w.desc(0).normal - n).norm(), 1e-15);
  const Vec3 base = Vec3(2, -1, 0.25);  // n·base = (2 − 2 + 0.5)/3 ... shift onto the plane
  const Vec3 on = base + (0.5 - n.dot(base)) * n;
  expect_contact(query_one(w, on - 0.3 * n, 0.1), 0, 0.3, n, on, 1e-12);
  expect_contact(query_one(w, on + 0.05 * n, 0.1), 0, -0.05, n, on, 1e-12);
  EXPECT_TRUE(query_one(w, on + 0.15 * n, 0.1).empty());
  EXPECT_TRUE(query_one(w, on - 0.05 * n, -0.1).empty());  // negative margin: deeper only
}

TEST(RigidWorld, QueryBoxRotatedAndTranslated) {
  const Vec3 half(0.3, 0.2, 0.1), c(1, -2, 0.5), rot(30, -20, 45);
  const Mat3 r = rot_deg(rot);
  RigidWorld w = make({box("b", half, c, rot, 0.0)});
  const auto at = [&](const Vec3& q) { return Vec3(c + r * q); };
  // Outside a face, 0.05 from it.
  expect_contact(query_one(w, at(Vec3(0.35, 0.01, 0.02)), 0.1), 0, -0.05, r.col(0),
                 at(Vec3(0.3, 0.01, 0.02)), 1e-12);
  // Inside: faces at 0.05 (x), 0.2 (y), 0.08 (z); the nearest wins.
  expect_contact(query_one(w, at(Vec3(0.25, 0.0, 0.02)), 0.1), 0, 0.05, r.col(0),
                 at(Vec3(0.3, 0.0, 0.02)), 1e-12);
  expect_contact(query_one(w, at(Vec3(-0.1, 0.05, -0.07)), 0.1), 0, 0.03, -r.col(2),
                 at(Vec3(-0.1, 0.05, -0.1)), 1e-12);
  // Outside an edge and a corner: a 3-4-5 triangle, 0.05 away.
  expect_contact(query_one(w, at(Vec3(0.33, 0.24, 0.0)), 0.1), 0, -0.05, r * Vec3(0.6, 0.8, 0),
                 at(Vec3(0.3, 0.2, 0.0)), 1e-12);
  expect_contact(query_one(w, at(Vec3(-0.3, -0.23, 0.14)), 0.1), 0, -0.05, r * Vec3(0, -0.6, 0.8),
                 at(Vec3(-0.3, -0.2, 0.1)), 1e-12);
  EXPECT_TRUE(query_one(w, at(Vec3(0.41, 0.0, 0.0)), 0.1).empty());
  EXPECT_TRUE(query_one(w, at(Vec3(0.3 + 0.06, 0.2 + 0.06, 0.1 + 0.06)), 0.1)
                  .empty());  // 0.104 from the corner
}

TEST(RigidWorld, QuerySphereAndCapsule) {
  const Vec3 cs(0.5, 0.5, 1), cc(-1, 0, 2), rot(0, 90, 30);  // capsule axis along R·z
  const Mat3 r = rot_deg(rot);
  RigidWorld w =
      make({sphere("s", 0.4, cs, 1.0), capsule("c", 0.2, 1.0, cc, rot, 1.0)}, Vec3::Zero());
  const Vec3 u = Vec3(2, -3, 6) / 7;
  expect_contact(query_one(w, cs + 0.5 * u, 0.2), 0, -0.1, u, cs + 0.4 * u, 1e-12);
  expect_contact(query_one(w, cs + 0.1 * u, 0.2), 0, 0.3, u, cs + 0.4 * u, 1e-12);
  EXPECT_TRUE(query_one(w, cs + 0.61 * u, 0.2).empty());
  const auto at = [&](const Vec3& q) { return Vec3(cc + r * q); };
  expect_contact(query_one(w, at(Vec3(0.3, 0, 0.4)), 0.2), 1, -0.1, r.col(0), at(Vec3(0.2, 0, 0.4)),
                 1e-12);
  expect_contact(query_one(w, at(Vec3(0.05, 0, -0.3)), 0.2), 1, 0.15, r.col(0),
                 at(Vec3(0.2, 0, -0.3)), 1e-12);
  expect_contact(query_one(w, at(Vec3(0, 0, 0.75)), 0.2), 1, -0.05, r.col(2), at(Vec3(0, 0, 0.7)),
                 1e-12);
  const Vec3 cap = Vec3(0, 0.6, -0.8);  // off the bottom cap's pole
  expect_contact(query_one(w, at(Vec3(0, 0, -0.5) + 0.1 * cap), 0.2), 1, 0.1, r * cap,
                 at(Vec3(0, 0, -0.5) + 0.2 * cap), 1e-12);
  EXPECT_TRUE(query_one(w, at(Vec3(0, 0, 0.95)), 0.2).empty());
}

TEST(RigidWorld, QueryReportsMovingBodyVelocityAtContact) {
  RigidDesc s = sphere("s", 0.5, Vec3(0, 0, 0), 1.0);
  s.velocity = Vec3(1, 0, 0);
  s.angular_velocity = Vec3(0, 0, 2);
  RigidWorld w = make({s}, Vec3::Zero());
  const auto c = query_one(w, Vec3(0, 0.45, 0), 0.1);
  ASSERT_EQ(c.size(), 1u);
  EXPECT_LT((c[0].rigid_velocity - Vec3(1 - 2 * 0.5, 0, 0)).norm(), 1e-15);  // v + ω × r
}

TEST(RigidWorld, QueryManyPointsCullsAndOrdersByBodyThenPoint) {
  const Vec3 half(0.3, 0.2, 0.1);
  RigidWorld w =
      make({plane("floor", Vec3::UnitZ(), -1.0), box("b", half, Vec3(0, 0, 0), Vec3(0, 0, 30), 0.0),
            sphere("far", 0.5, Vec3(50, 0, 0), 0.0)});
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.2, 1.2);
  Mat3X pts(3, 4000);
  for (int i = 0; i < pts.cols(); ++i) pts.col(i) = Vec3(u(rng), u(rng), u(rng));
  pts.col(17) = Vec3(NAN, 0, 0);  // ignored, not a crash
  const double margin = 0.05;
  std::vector<PointContact> out;
  w.query_points(pts, margin, out);
  const Mat3 rt = rot_deg(Vec3(0, 0, 30)).transpose();
  int expect_plane = 0, expect_box = 0;
  for (int i = 0; i < pts.cols(); ++i) {
    if (i == 17) continue;
    expect_plane += pts(2, i) + 1.0 < margin;
    expect_box += box_sdf(rt * pts.col(i), half) < margin;
  }
  int got_plane = 0, got_box = 0;
  for (size_t k = 0; k < out.size(); ++k) {
    if (k > 0) {
      const bool ordered = out[k - 1].rigid < out[k].rigid ||
                           (out[k - 1].rigid == out[k].rigid && out[k - 1].point < out[k].point);
      ASSERT_TRUE(ordered) << k;
    }
    ASSERT_NE(out[k].point, 17);
    ASSERT_NE(out[k].rigid, 2);
    if (out[k].rigid == 0) ++got_plane;
    if (out[k].rigid == 1) {
      ++got_box;
      EXPECT_NEAR(out[k].depth, -box_sdf(rt * pts.col(out[k].point), half), 1e-12);
    }
  }
  EXPECT_EQ(got_plane, expect_plane);
  EXPECT_EQ(got_box, expect_box);
  EXPECT_GT(expect_box, 20);
  // Same answer again, into the same storage.
  const auto first = out;
  const auto* data = out.data();
  w.query_points(pts, margin, out);
  EXPECT_EQ(out.data(), data);
  ASSERT_EQ(out.size(), first.size());
  for (size_t k = 0; k < out.size(); ++k) EXPECT_EQ(out[k].rigid_point, first[k].rigid_point);
  w.query_points(pts, NAN, out);
  EXPECT_TRUE(out.empty());
}

/// Signed distance, normal and closest point from Bullet's GJK (EPA when penetrating) between
/// a tiny sphere at p and `shape` at `xf`.
double gjk_distance(const btConvexShape& shape, const btTransform& xf, const Vec3& p, Vec3& normal,
                    Vec3& point) {
  const double probe_r = 1e-6;
  btSphereShape probe(probe_r);
  btVoronoiSimplexSolver simplex;
  btGjkEpaPenetrationDepthSolver epa;
  btGjkPairDetector gjk(&probe, &shape, &simplex, &epa);
  btDiscreteCollisionDetectorInterface::ClosestPointInput in;
  in.m_transformA.setIdentity();
  in.m_transformA.setOrigin(btVector3(p.x(), p.y(), p.z()));
  in.m_transformB = xf;
  btPointCollector out;
  gjk.getClosestPoints(in, out, nullptr);
  EXPECT_TRUE(out.m_hasResult);
  normal = Vec3(out.m_normalOnBInWorld.x(), out.m_normalOnBInWorld.y(), out.m_normalOnBInWorld.z());
  point = Vec3(out.m_pointInWorld.x(), out.m_pointInWorld.y(), out.m_pointInWorld.z());
  return out.m_distance + probe_r;
}

btTransform bt_pose(const Vec3& c, const Mat3& r) {
  btTransform t;
  t.setOrigin(btVector3(c.x(), c.y(), c.z()));
  t.setBasis(
      btMatrix3x3(r(0, 0), r(0, 1), r(0, 2), r(1, 0), r(1, 1), r(1, 2), r(2, 0), r(2, 1), r(2, 2)));
  return t;
}

TEST(RigidWorld, QueryAgreesWithBulletGjk) {
  // The analytic distances are what Bullet's own narrow phase computes for the same shapes.
  const Vec3 half(0.3, 0.2, 0.1), cb(0.2, 0.1, -0.3), rb(15, -40, 70);
  const Vec3 cs(2, 0, 0), cc(-2, 1, 0.5), rc(60, 0, -25);
  const double rs = 0.35, rcap = 0.15, hcap = 0.8;
  RigidWorld w = make({box("b", half, cb, rb, 1.0), sphere("s", rs, cs, 1.0),
                       capsule("c", rcap, hcap, cc, rc, 1.0)},
                      Vec3::Zero());
  btBoxShape bbox(btVector3(half.x(), half.y(), half.z()));
  bbox.setMargin(0.0);  // GJK on the exact box (no rounding at edges and corners)
  btSphereShape bsph(rs);
  btCapsuleShapeZ bcap(rcap, hcap);
  const btConvexShape* shapes[3] = {&bbox, &bsph, &bcap};
  const btTransform xf[3] = {bt_pose(cb, rot_deg(rb)), bt_pose(cs, Mat3::Identity()),
                             bt_pose(cc, rot_deg(rc))};
  const Vec3 centres[3] = {cb, cs, cc};
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-0.6, 0.6);
  int compared = 0, inside = 0;
  for (int body = 0; body < 3; ++body)
    for (int i = 0; i < 300; ++i) {
      const Vec3 p = centres[body] + Vec3(u(rng), u(rng), u(rng));
      if (body == 0 && near_box_medial(rot_deg(rb).transpose() * (p - cb), half, 1e-3)) continue;
      Vec3 n, q;
      const double d = gjk_distance(*shapes[body], xf[body], p, n, q);
      auto c = query_one(w, p, 10.0);
      std::erase_if(c, [&](const PointContact& x) { return x.rigid != body; });
      ASSERT_EQ(c.size(), 1u);
      // EPA (penetration) converges to about 1e-9 here; GJK (separation) to rounding.
      const double tol = d < 0 ? 1e-7 : 1e-9;
      EXPECT_NEAR(-c[0].depth, d, tol) << body << ": " << p.transpose();
      EXPECT_LT((c[0].normal - n).norm(), 1e3 * tol) << body << ": " << p.transpose();
      EXPECT_LT((c[0].rigid_point - q).norm(), 1e3 * tol) << body << ": " << p.transpose();
      ++compared;
      inside += d < 0;
    }
  EXPECT_GT(compared, 800);
  EXPECT_GT(inside, 40);
}

// ---- meshes -------------------------------------------------------------------------------

/// A unit cube (±0.5) as OBJ with per-face normals (so assimp keeps 24 vertices apart);
/// `inward` flips the winding.
std::string write_cube_obj(const std::string& name, bool inward) {
  const std::string path = (fs::path(test::scratch_dir("rigid_world")) / name).string();
  std::ofstream f(path);
  f << "# unit cube\n";
  for (int i = 0; i < 8; ++i) {
    const double x = ((i + 1) / 2 % 2) ? 0.5 : -0.5, y = (i % 4 >= 2) ? 0.5 : -0.5,
                 z = i >= 4 ? 0.5 : -0.5;
    f << "v " << x << " " << y << " " << z << "\n";
  }
  // v1..v4 = bottom (−,−) (+,−) (+,+) (−,+); v5..v8 the same on top.
  const int faces[12][3] = {{1, 4, 3}, {1, 3, 2}, {5, 6, 7}, {5, 7, 8}, {1, 2, 6}, {1, 6, 5},
                            {4, 8, 7}, {4, 7, 3}, {1, 5, 8}, {1, 8, 4}, {2, 3, 7}, {2, 7, 6}};
  const char* normals[6] = {"0 0 -1", "0 0 1", "0 -1 0", "0 1 0", "-1 0 0", "1 0 0"};
  for (const char* n : normals) f << "vn " << n << "\n";
  for (int t = 0; t < 12; ++t) {
    const int a = faces[t][0], b = inward ? faces[t][2] : faces[t][1],
              c = inward ? faces[t][1] : faces[t][2];
    const int vn = t / 2 + 1;
    f << "f " << a << "//" << vn << " " << b << "//" << vn << " " << c << "//" << vn << "\n";
  }
  return path;
}

RigidDesc mesh(const std::string& name, const std::string& path, const Vec3& pos, const Vec3& rot) {
  RigidDesc d;
  d.name = name, d.shape = RigidShape::Mesh, d.mesh = path, d.position = pos, d.rotation_deg = rot;
  return d;
}

void check_mesh_cube(const RigidWorld& w, const Vec3& c, const Mat3& r) {
  const Vec3 half = Vec3::Constant(0.5);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-0.9, 0.9);
  const double margin = 0.2;
  int inside = 0, near = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 q(u(rng), u(rng), u(rng));
    if (near_box_medial(q, half, 1e-6)) continue;
    Vec3 grad;
    const double sd = box_sdf(q, half, &grad);
    const auto con = query_one(w, c + r * q, margin);
    if (sd >= margin) {
      EXPECT_TRUE(con.empty()) << q.transpose();
      continue;
    }
    ASSERT_EQ(con.size(), 1u) << q.transpose() << " sd " << sd;
    EXPECT_NEAR(con[0].depth, -sd, 1e-12) << q.transpose();
    EXPECT_LT((con[0].normal - r * grad).norm(), 1e-9) << q.transpose();
    EXPECT_NEAR(box_sdf(r.transpose() * (con[0].rigid_point - c), half), 0.0, 1e-12);
    inside += sd < 0;
    near += sd >= 0;
  }
  EXPECT_GT(inside, 200);
  EXPECT_GT(near, 200);
}

TEST(RigidWorld, QueryClosedMeshMatchesCubeDistance) {
  const Vec3 c(0.5, -1, 2), rot(20, 35, -50);
  RigidWorld w = make({mesh("rock", write_cube_obj("cube.obj", false), c, rot)});
  EXPECT_FALSE(w.is_dynamic(0));
  check_mesh_cube(w, c, rot_deg(rot));
  // Deep inside (farther than the margin from every face) still counts.
  expect_contact(query_one(w, c + rot_deg(rot) * Vec3(0.05, 0, 0), 0.01), 0, 0.45,
                 rot_deg(rot).col(0), c + rot_deg(rot) * Vec3(0.5, 0, 0), 1e-12);
}

int g_bullet_allocs = 0;
void* counting_alloc(size_t n) {
  ++g_bullet_allocs;
  return std::malloc(n);
}
void counting_free(void* p) { std::free(p); }

TEST(RigidWorld, WarmQueryDoesNotAllocate) {
  RigidWorld w =
      make({mesh("rock", write_cube_obj("cube4.obj", false), Vec3::Zero(), Vec3(10, 0, 0)),
            box("b", Vec3::Constant(0.3), Vec3(1, 0, 0), Vec3::Zero(), 1.0),
            plane("floor", Vec3::UnitZ(), -0.4)});
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> u(-0.8, 0.8);
  Mat3X pts(3, 2000);
  for (int i = 0; i < pts.cols(); ++i) pts.col(i) = Vec3(u(rng), u(rng), u(rng));
  std::vector<PointContact> out;
  w.query_points(pts, 0.1, out);
  ASSERT_GT(out.size(), 500u);
  const auto* data = out.data();
  btAlignedAllocSetCustom(counting_alloc, counting_free);  // Bullet allocates through this
  w.query_points(pts, 0.1, out);
  btAlignedAllocSetCustom(nullptr, nullptr);
  EXPECT_EQ(g_bullet_allocs, 0);
  EXPECT_EQ(out.data(), data);
}

TEST(RigidWorld, InwardWoundMeshIsFlippedWithAWarning) {
  Warnings warn;
  auto r = RigidWorld::create(
      {mesh("rock", write_cube_obj("cube_in.obj", true), Vec3::Zero(), Vec3::Zero())}, Vec3::Zero(),
      warn);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  ASSERT_EQ(warn.size(), 1u);
  EXPECT_NE(warn[0].find("rigid.rock.mesh"), std::string::npos) << warn[0];
  EXPECT_NE(warn[0].find("flipped"), std::string::npos) << warn[0];
  check_mesh_cube(*r, Vec3::Zero(), Mat3::Identity());
}

TEST(RigidWorld, MeshStaticContactWithBulletBodies) {
  // A dynamic box dropped on the mesh cube comes to rest on its top face (z = 0.5).
  RigidDesc b = box("crate", Vec3(0.1, 0.1, 0.05), Vec3(0.1, 0, 1.0), Vec3::Zero(), 1.0);
  RigidWorld w =
      make({mesh("rock", write_cube_obj("cube2.obj", false), Vec3::Zero(), Vec3::Zero()), b});
  for (int i = 0; i < 2 * 240; ++i) w.step(1.0 / 240);
  EXPECT_NEAR(w.pose(1).position.z(), 0.55, 0.01 * 0.05);
  EXPECT_LT(w.pose(1).velocity.norm(), 1e-3);
}

/// A prism z ∈ [−0.5, 0.5] over the square [−1, 1]² with a thin notch cut down to the origin:
/// the notch's bottom edge is reflex with faces meeting at 345.7° (coordinates exact in float, as
/// assimp reads them), where the sign of the nearest face's normal alone is wrong on part of the
/// inside.
const Vec3 kNotch[7] = {{-1, -1, 0}, {1, -1, 0},     {1, 1, 0}, {0.125, 1, 0},
                        {0, 0, 0},   {-0.125, 1, 0}, {-1, 1, 0}};

std::string write_notch_obj(const std::string& name) {
  const std::string path = (fs::path(test::scratch_dir("rigid_world")) / name).string();
  std::ofstream f(path);
  for (double z : {-0.5, 0.5})
    for (const Vec3& p : kNotch) f << "v " << p.x() << " " << p.y() << " " << z << "\n";
  // Caps: a fan around the reflex vertex (5 and 12, 1-based), which sees every other vertex,
  const int fan[5][2] = {{6, 7}, {7, 1}, {1, 2}, {2, 3}, {3, 4}};
  // counter-clockwise seen from +z: the top (vertices 8..14) as listed, the bottom reversed.
  for (const auto& e : fan)
    f << "f 12 " << e[0] + 7 << " " << e[1] + 7 << "\n"
      << "f 5 " << e[1] << " " << e[0] << "\n";
  for (int i = 1; i <= 7; ++i) {
    const int j = i % 7 + 1;
    f << "f " << i << " " << j << " " << j + 7 << "\n"
      << "f " << i << " " << j + 7 << " " << i + 7 << "\n";
  }
  return path;
}

/// Signed distance to the notched prism: the 2-D polygon's (edges, crossing-number sign)
/// combined with the slab |z| ≤ 0.5.
double notch_sdf(const Vec3& p) {
  double d = 1e9;
  bool in = false;
  for (int i = 0; i < 7; ++i) {
    const Eigen::Vector2d a = kNotch[i].head<2>(), b = kNotch[(i + 1) % 7].head<2>(),
                          q = p.head<2>();
    const double t = std::clamp((q - a).dot(b - a) / (b - a).squaredNorm(), 0.0, 1.0);
    d = std::min(d, (q - a - t * (b - a)).norm());
    if ((a.y() > q.y()) != (b.y() > q.y()) &&
        q.x() < a.x() + (q.y() - a.y()) / (b.y() - a.y()) * (b.x() - a.x()))
      in = !in;
  }
  const Eigen::Vector2d w(in ? -d : d, std::abs(p.z()) - 0.5);
  return std::min(w.maxCoeff(), 0.0) + w.cwiseMax(0.0).norm();
}

TEST(RigidWorld, QueryConcaveMeshUsesPseudoNormals) {
  Warnings warn;
  const Vec3 c(0, 0, 1), rot(0, 0, 20);
  auto r =
      RigidWorld::create({mesh("notch", write_notch_obj("notch.obj"), c, rot)}, Vec3::Zero(), warn);
  ASSERT_TRUE(r.ok()) << r.error().to_string();
  ASSERT_TRUE(warn.empty()) << warn.front();
  const Mat3 rm = rot_deg(rot);
  // Inside, below the notch's tip, nearly along the inward side of one notch face.
  const Vec3 dir = Vec3(1, -0.15, 0).normalized();
  expect_contact(query_one(*r, c + rm * (0.1 * dir), 0.05), 0, 0.1, -(rm * dir), c, 1e-12);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.2, 1.2);
  int inside = 0;
  for (int i = 0; i < 3000; ++i) {
    const Vec3 q(u(rng), u(rng), 0.5 * u(rng));
    const double sd = notch_sdf(q);
    const auto con = query_one(*r, c + rm * q, 0.1);
    if (sd >= 0.1) {
      EXPECT_TRUE(con.empty()) << q.transpose();
      continue;
    }
    ASSERT_EQ(con.size(), 1u) << q.transpose();
    EXPECT_NEAR(con[0].depth, -sd, 1e-12) << q.transpose();
    inside += sd < 0;
  }
  EXPECT_GT(inside, 1000);
}

TEST(RigidWorld, BoxEdgesAreSharpInContacts) {
  // A capsule lying across the upward edge of a box turned 45° rests at the edge's true
  // height: Bullet's default box margin (0.04) would round the edge and sink it 0.017.
  const double rad = 0.05;
  const Vec3 knife_half(0.1, 1.0, 0.1);
  const double edge_z = 0.1 * std::sqrt(2.0);
  RigidWorld w = make({box("knife", knife_half, Vec3::Zero(), Vec3(0, 45, 0), 0.0),
                       capsule("rod", rad, 0.6, Vec3(0, 0, edge_z + rad), Vec3(0, 90, 0), 1.0)});
  for (int i = 0; i < 30; ++i) w.step(1.0 / 240);
  EXPECT_NEAR(w.pose(1).position.z(), edge_z + rad, 1e-4);  // margin 1e-4 → 4e-5 low
}

TEST(RigidWorld, CapsuleAxisIsLocalZ) {
  // Turned 90° about x, a capsule along local z lies on the floor (its centre at z = r);
  // one along Bullet's default y would stand and be pushed up to h/2 + r.
  const double rad = 0.1, h = 0.8;
  RigidWorld w = make({plane("floor", Vec3::UnitZ(), 0.0),
                       capsule("rod", rad, h, Vec3(0, 0, rad), Vec3(90, 0, 0), 1.0)});
  for (int i = 0; i < 120; ++i) w.step(1.0 / 240);
  EXPECT_NEAR(w.pose(1).position.z(), rad, 0.01 * rad);
  Mat3X x;
  std::vector<std::array<int, 3>> t;
  w.surface_triangles(1, x, t, 1.0, Vec3::Zero());
  EXPECT_NEAR(x.row(1).maxCoeff() - x.row(1).minCoeff(), h + 2 * rad, 1e-3);
}

// ---- bad input ----------------------------------------------------------------------------

void expect_mentions(const std::string& s, const std::string& part) {
  EXPECT_NE(s.find(part), std::string::npos) << s;
}

TEST(RigidWorld, ErrorsNameTheBodyAndKey) {
  RigidDesc p = plane("floor", Vec3::UnitZ(), 0.0);
  p.mass = 1.0;
  expect_mentions(create_error({p}), "rigid.floor.mass");
  expect_mentions(create_error({sphere("ball", -0.1, Vec3::Zero(), 1.0)}), "rigid.ball.radius");
  expect_mentions(create_error({capsule("pill", 0.0, 1.0, Vec3::Zero(), Vec3::Zero(), 1.0)}),
                  "rigid.pill.radius");
  expect_mentions(create_error({box("b", Vec3(1, 0, 1), Vec3::Zero(), Vec3::Zero(), 1.0)}),
                  "rigid.b.half_extents");
  expect_mentions(create_error({plane("tilt", Vec3::Zero(), 0.0)}), "rigid.tilt.normal");
  expect_mentions(create_error({box("b", Vec3::Ones(), Vec3(0, NAN, 0), Vec3::Zero(), 1.0)}),
                  "rigid.b.position");
  expect_mentions(create_error({sphere("ball", 1.0, Vec3::Zero(), INFINITY)}), "rigid.ball.mass");
  expect_mentions(
      create_error({sphere("a", 1.0, Vec3::Zero(), 1.0), sphere("a", 1.0, Vec3::Zero(), 1.0)}),
      "rigid.a.name");
  const std::string missing = (fs::path(test::scratch_dir("rigid_world")) / "no_such.obj").string();
  const std::string s = create_error({mesh("rock", missing, Vec3::Zero(), Vec3::Zero())});
  expect_mentions(s, "rigid.rock.mesh");
  expect_mentions(s, "no_such.obj");
  RigidDesc heavy = mesh("rock", write_cube_obj("cube3.obj", false), Vec3::Zero(), Vec3::Zero());
  heavy.mass = 2.0;
  expect_mentions(create_error({heavy}), "rigid.rock.mass");
  const std::string junk = (fs::path(test::scratch_dir("rigid_world")) / "junk.obj").string();
  std::ofstream(junk) << "this is not a mesh\n\x01\x02\n";
  expect_mentions(create_error({mesh("junk", junk, Vec3::Zero(), Vec3::Zero())}),
                  "rigid.junk.mesh");
  Warnings w;
  auto g = RigidWorld::create({}, Vec3(0, 0, NAN), w);
  ASSERT_FALSE(g.ok());
  expect_mentions(g.error().to_string(), "gravity");
}

TEST(RigidWorld, BadRuntimeInputIsIgnored) {
  RigidWorld w = make({sphere("s", 0.5, Vec3(0, 0, 1), 1.0)}, Vec3::Zero());
  const RigidPose p0 = w.pose(0);
  w.apply_force(0, Vec3(NAN, 0, 0), Vec3::Zero());
  w.step(NAN);
  w.step(-1.0);
  RigidPose bad = p0;
  bad.position.x() = INFINITY;
  w.set_pose(0, bad);
  bad = p0;
  bad.orientation.coeffs().setZero();
  w.set_pose(0, bad);
  w.step(0.01);
  EXPECT_EQ(w.pose(0).position, p0.position);
  EXPECT_EQ(w.linear_momentum(), Vec3::Zero());
  EXPECT_EQ(w.find("nobody"), -1);
}

// ---- rendering ----------------------------------------------------------------------------

double signed_volume(const Mat3X& x, const std::vector<std::array<int, 3>>& t) {
  double v = 0;
  for (const auto& f : t) v += x.col(f[0]).dot(x.col(f[1]).cross(x.col(f[2]))) / 6;
  return v;
}

TEST(RigidWorld, SurfaceTriangles) {
  const Vec3 half(0.3, 0.2, 0.1), c(1, 2, 3), rot(30, -20, 45);
  RigidWorld w = make({box("b", half, c, rot, 1.0), plane("floor", Vec3(0, 0, 2), 0.5),
                       sphere("s", 0.4, Vec3(0, 0, 5), 0.0),
                       capsule("c", 0.2, 1.0, Vec3(3, 0, 0), Vec3(90, 0, 0), 0.0)},
                      Vec3::Zero());
  Mat3X x;
  std::vector<std::array<int, 3>> t;
  w.surface_triangles(0, x, t, 10.0, Vec3::Zero());
  EXPECT_EQ(t.size(), 12u);
  const Vec3 ext = rot_deg(rot).cwiseAbs() * half;  // AABB half-size of the rotated box
  EXPECT_LT((x.rowwise().maxCoeff() - (c + ext)).norm(), 1e-12);
  EXPECT_LT((x.rowwise().minCoeff() - (c - ext)).norm(), 1e-12);
  EXPECT_NEAR(signed_volume(x, t), 8 * half.prod(), 1e-12);  // outward winding

  w.surface_triangles(1, x, t, 4.0, Vec3(1, -2, 7));
  ASSERT_EQ(t.size(), 2u);
  EXPECT_LT((x.rowwise().mean() - Vec3(1, -2, 0.5)).norm(), 1e-12);
  EXPECT_LT((x.row(2).array() - 0.5).abs().maxCoeff(), 1e-12);
  EXPECT_NEAR((x.col(1) - x.col(0)).norm(), 4.0, 1e-12);
  EXPECT_GT((x.col(1) - x.col(0)).cross(x.col(2) - x.col(0)).z(), 0);  // faces +normal

  w.surface_triangles(2, x, t, 1.0, Vec3::Zero());
  EXPECT_NEAR(((x.colwise() - Vec3(0, 0, 5)).colwise().norm().array() - 0.4).abs().maxCoeff(), 0.0,
              1e-12);
  const double vs = 4.0 / 3 * kPi * 0.4 * 0.4 * 0.4;
  EXPECT_NEAR(signed_volume(x, t), vs, 0.03 * vs);

  w.surface_triangles(3, x, t, 1.0, Vec3::Zero());
  const double vc = kPi * 0.04 * 1.0 + 4.0 / 3 * kPi * 0.008;
  EXPECT_NEAR(signed_volume(x, t), vc, 0.03 * vc);
  EXPECT_NEAR(x.row(1).maxCoeff(), 0.7, 1e-12);  // axis z rotated 90° about x onto −y/+y
  EXPECT_NEAR(x.row(1).minCoeff(), -0.7, 1e-12);
}

}  // namespace
}  // namespace quilt
