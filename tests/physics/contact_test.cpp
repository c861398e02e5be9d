// Contact between deformable bodies and Bullet rigid bodies (issue 7), each test against an
// independent expectation: a dropped body comes to rest on the ground without sinking; a box
// dropped on the pinned hammock rests on it and never passes through; a free body hit by a
// sphere keeps the total momentum; on an incline, Coulomb friction holds below the friction
// angle and lets the body slide above it with the analytic acceleration g(sin θ − μ cos θ).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "quilt/components/fem_model.hpp"
#include "quilt/components/step_forces.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/world.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

std::unique_ptr<World> world_from(const std::string& text, const std::string& name) {
  return test::world_from_toml(text, "contact/" + name);
}

double kinetic(World& w) { return test::kinetic_energy(w); }

Vec3 deformable_momentum(World& w) {
  Vec3 p = Vec3::Zero();
  for (BodyId b = 0; b < w.body_count(); ++b) {
    const VecX& m = w.registry().get<FemModel>(w.entity(b)).vertex_mass;
    const Mat3X v = w.velocities(b);
    for (int k = 0; k < v.cols(); ++k) p += m[k] * v.col(k);
  }
  return p;
}

// A 0.4 × 0.2 × 0.2 m block in two domains, released tilted 10° with its low corner 0.27 m up.
std::string drop_scene(const std::string& method) {
  return "[simulation]\ndt = 0.011111111111111112\n"
         "[[body]]\nname = \"block\"\nmethod = \"" + method + "\"\n"
         "mesh = { box = [0.4, 0.2, 0.2], cells = [8, 4, 4], origin = [-0.2, -0.1, 0.3] }\nmodes = 12\n"
         "[body.material]\nyoungs_modulus = 1e5\npoisson_ratio = 0.3\n"
         "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.0]]\n"
         "[body.initial]\nrotation_deg = [0, 10, 0]\n"
         "[[rigid]]\nname = \"ground\"\nshape = \"plane\"\nnormal = [0, 0, 1]\n";
}

TEST(Contact, DroppedBodyComesToRestOnTheGround) {
  for (const std::string method : {"multidomain", "full"}) {
    std::string text = drop_scene(method);
    if (method == "full") text.replace(text.find("[body.domains]"), std::string("[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.0]]\n").size(), "");
    auto w = world_from(text, "drop_" + method);
    ASSERT_TRUE(w);
    const double size = 0.4;
    double deepest = 0.0, peak_ke = 0.0;
    std::vector<double> ke;
    for (int s = 0; s < 270; ++s) {  // 3 s
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << method << " step " << s << ": " << st.message;
      const Mat3X x = w->positions(0);
      deepest = std::max(deepest, -x.row(2).minCoeff());
      ke.push_back(kinetic(*w));
      peak_ke = std::max(peak_ke, ke.back());
    }
    std::printf("[ %s ] deepest penetration %.3g m (%.3g%% of %.1f m), KE peak %.3g J, at 2 s %.3g J, at 3 s %.3g J\n",
                method.c_str(), deepest, 100 * deepest / size, size, peak_ke, ke[179], ke.back());
    EXPECT_LT(deepest, 0.01 * size) << method;
    // It landed (the contact set is not empty) and came to rest: the kinetic energy decays.
    EXPECT_GT(w->contact_count(0), 10) << method;
    EXPECT_LT(ke[179], 1e-3 * peak_ke) << method;
    EXPECT_LT(ke.back(), 1e-4 * peak_ke) << method;
    // Resting on the ground: the lowest point is at the surface (within the penetration bound).
    const Mat3X x = w->positions(0);
    EXPECT_NEAR(x.row(2).minCoeff(), 0.0, 0.01 * size) << method;
  }
}

TEST(Contact, BoxOnThePinnedHammockRestsOnItAndNeverPassesThrough) {
  const std::string mesh = std::string(QUILT_SOURCE_DIR) + "/assets/meshes/mat40x40/mat40x40.msh";
  const std::string text =
      "[simulation]\ndt = 0.011111111111111112\nbake_dir = \"bakes\"\n"
      "[[body]]\nname = \"hammock\"\nmesh = \"" + mesh + "\"\nmodes = 20\n"
      "[body.initial]\nrotation_deg = [90, 0, 0]\ntranslation = [0, 0, 0.6]\n"
      "[body.material]\nyoungs_modulus = 3e5\npoisson_ratio = 0.3\n"
      "[body.damping]\nalpha = 0.5\n"
      "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, -0.3], [1, 0, 0, -0.1], [1, 0, 0, 0.1], [1, 0, 0, 0.3]]\n"
      "[[body.pins]]\nbox = [[-0.501, -1, -1], [-0.49, 1, 2]]\n"
      "[[body.pins]]\nbox = [[0.49, -1, -1], [0.501, 1, 2]]\n"
      "[[body.probes]]\nname = \"centre\"\npoint = [0, 0, 0.6]\n"
      "[[rigid]]\nname = \"box\"\nshape = \"box\"\nhalf_extents = [0.1, 0.1, 0.05]\nposition = [0, 0, 0.8]\nmass = 2.0\n";
  auto w = world_from(text, "hammock_box");
  ASSERT_TRUE(w);
  const int box = w->find_rigid("box");
  ASSERT_EQ(box, 0);
  const Vec3 half(0.1, 0.1, 0.05);
  double deepest = 0.0, rest_z = 0.6;
  for (int s = 0; s < 360; ++s) {  // 4 s
    const StepStatus st = w->step();
    ASSERT_TRUE(st.ok()) << "step " << s << ": " << st.message;
    // How deep any sheet vertex is inside the box (in the box's frame: it may tilt).
    const RigidStateRecord b = w->rigid_state(box).value();
    const Mat3 R = b.orientation.toRotationMatrix();
    const Mat3X x = w->positions(0);
    for (int k = 0; k < x.cols(); ++k) {
      const Vec3 l = R.transpose() * (x.col(k) - b.position);
      deepest = std::max(deepest, (half - l.cwiseAbs()).minCoeff());
    }
  }
  const RigidStateRecord r = w->rigid_state(box).value();
  const double centre = w->probe_samples()[0].position.z();
  std::printf("[ hammock ] box at z = %.4f m, speed %.2g m/s; hammock centre %.4f m (rest %.4f); deepest sheet vertex inside the box %.3g m\n",
              r.position.z(), r.velocity.norm(), centre, rest_z, deepest);
  EXPECT_LT(centre, rest_z - 0.02) << "the hammock does not sag under the box";
  EXPECT_LT(deepest, 0.01) << "a sheet vertex went more than 1 cm into the box";
  EXPECT_LT(r.velocity.norm(), 0.02) << "the box is not at rest";
  EXPECT_LT(r.position.z(), 0.6) << "the box did not come down onto the sheet";
  EXPECT_GT(r.position.z() - 0.05, centre - 0.02) << "the box is below the sheet";
}

TEST(Contact, SphereHittingAFreeBodyConservesMomentum) {
  const std::string text =
      "[simulation]\ndt = 0.011111111111111112\ngravity = [0, 0, 0]\n"
      "[[body]]\nname = \"bar\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2], origin = [-0.2, -0.05, -0.05] }\nmodes = 10\n"
      "[body.material]\nyoungs_modulus = 2e5\npoisson_ratio = 0.3\ndensity = 500\n"
      "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.0]]\n"
      "[[rigid]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.05\nposition = [0.1, 0, 0.3]\nmass = 1.0\nvelocity = [0, 0, -3]\n";
  auto w = world_from(text, "sphere_hit");
  ASSERT_TRUE(w);
  const Vec3 p0 = deformable_momentum(*w) + 1.0 * w->rigid_state(0)->velocity;
  int contact_steps = 0;
  double worst = 0.0, e_max = 0.0;
  const double e0 = kinetic(*w) + 0.5 * 1.0 * w->rigid_state(0)->velocity.squaredNorm();
  for (int s = 0; s < 90; ++s) {
    { const StepStatus st = w->step(); ASSERT_TRUE(st.ok()) << "step " << s << ": " << st.message; }
    contact_steps += w->contact_count(0) > 0;
    const Vec3 p = deformable_momentum(*w) + 1.0 * w->rigid_state(0)->velocity;
    worst = std::max(worst, (p - p0).norm() / p0.norm());
    const RigidStateRecord r = w->rigid_state(0).value();
    e_max = std::max(e_max, kinetic(*w) + 0.5 * r.velocity.squaredNorm() + 0.5 * 0.001 * r.angular_velocity.squaredNorm());
  }
  // Contact only dissipates: the kinetic energy of bar and sphere never exceeds the sphere's.
  std::printf("[ sphere ] kinetic energy %.4f J at the start, at most %.4f J\n", e0, e_max);
  EXPECT_LT(e_max, e0 * (1 + 1e-6));
  const Vec3 pb = deformable_momentum(*w);
  std::printf("[ sphere ] %d steps in contact; bar momentum %.3f %.3f %.3f (of %.3f); worst |ΔP|/|P0| = %.2e\n",
              contact_steps, pb.x(), pb.y(), pb.z(), p0.norm(), worst);
  EXPECT_GT(contact_steps, 0) << "the sphere never touched the bar";
  EXPECT_GT(-pb.z(), 0.3 * p0.norm()) << "the bar was not pushed";
  EXPECT_LT(worst, 0.01);
}

// Momentum of the bar and the sphere, linear and angular about a fixed point q, which the hit
// should only exchange. The contact impulses are fixed at the solve's velocities and the bar's
// angular momentum correction counts their torque (x₀ − c) × f, the arm at which the sphere takes
// −f (ContactImpulses, MomentumCorrection); before, the correction stood aside on contact steps
// and the central hit leaked 4.0e-5 of |L|, the off-centre one 2.5e-4.
struct HitMomentum {
  double p_drift = 0, L_drift = 0;
  double L_drift_contact = 0;  ///< the same up to the last contact step
  int contact_steps = 0;
};
HitMomentum sphere_hit_momentum(double x_hit, double friction, const std::string& tag, double spin = 0.0) {
  char text[1200];
  std::snprintf(text, sizeof text,
                "[simulation]\ndt = 0.011111111111111112\ngravity = [0, 0, 0]\n"
                "[[body]]\nname = \"bar\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2], origin = [-0.2, -0.05, -0.05] }\nmodes = 10\n"
                "[body.material]\nyoungs_modulus = 2e5\npoisson_ratio = 0.3\ndensity = 500\n"
                "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.0]]\n"
                "[body.contact]\nfriction = %.17g\n"
                "[body.initial]\nangular_velocity = [0, 0, %.17g]\n"
                "[[rigid]]\nname = \"ball\"\nshape = \"sphere\"\nradius = 0.05\nposition = [%.17g, 0, 0.3]\nmass = 1.0\nvelocity = [0, 0, -3]\nfriction = %.17g\n",
                friction, spin, x_hit, friction);
  HitMomentum out;
  auto w = world_from(text, tag);
  EXPECT_TRUE(w);
  if (!w) return out;
  const Vec3 q(1.0, 0.5, 0.0);
  const double I_ball = 0.4 * 1.0 * 0.05 * 0.05;
  auto totals = [&](Vec3& P, Vec3& L) {
    const VecX& m = w->registry().get<FemModel>(w->entity(0)).vertex_mass;
    const Mat3X x = w->positions(0), v = w->velocities(0);
    P.setZero();
    L.setZero();
    for (int k = 0; k < x.cols(); ++k) P += m[k] * v.col(k), L += m[k] * (x.col(k) - q).cross(v.col(k));
    const RigidStateRecord r = w->rigid_state(0).value();
    P += r.velocity;
    L += (r.position - q).cross(r.velocity) + I_ball * r.angular_velocity;
  };
  Vec3 P0, L0;
  totals(P0, L0);
  for (int s = 0; s < 90; ++s) {
    const StepStatus st = w->step();
    EXPECT_TRUE(st.ok()) << st.message;
    if (!st.ok()) break;
    out.contact_steps += w->contact_count(0) > 0;
    Vec3 P, L;
    totals(P, L);
    out.p_drift = std::max(out.p_drift, (P - P0).norm() / P0.norm());
    out.L_drift = std::max(out.L_drift, (L - L0).norm() / L0.norm());
    if (w->contact_count(0) > 0) out.L_drift_contact = out.L_drift;
  }
  return out;
}

// The bar spinning at 10 rad/s about z when the sphere hits its middle (h|ω| = 0.11 a step, a
// fast turn): on the contact steps the correction restores the whole vector L, on the others |L|
// alone, with the solve's tilt. Measured: linear momentum 3e-14; L about a fixed point 1.4e-8 up
// to the last contact step (2 rad/s: 1.1e-10, 20 rad/s: 1.1e-7: the tilt of the steps before the
// hit, the same with 30 Newton iterations on δω instead of 8), then the vibrating bar's direction
// drifts: 2.8e-4 after 1 s (2 rad/s 3.2e-5, 20 rad/s 5.2e-4), friction μ = 0.5 alike.
TEST(Contact, SpinningBarHitKeepsMomentumOverTheHit) {
  const HitMomentum h = sphere_hit_momentum(0.0, 0.0, "sphere_spinning", 10.0);
  std::printf("[ sphere ] spinning bar (10 rad/s), central hit (%d contact steps): |ΔP|/|P0| %.1e, |ΔL|/|L0| %.1e "
              "to the last contact step, %.1e after 1 s\n",
              h.contact_steps, h.p_drift, h.L_drift_contact, h.L_drift);
  EXPECT_GT(h.contact_steps, 0);
  EXPECT_LT(h.p_drift, 1e-12);
  EXPECT_LT(h.L_drift_contact, 1e-7);
  EXPECT_LT(h.L_drift, 1e-3);
}

TEST(Contact, SphereHitKeepsLinearMomentumAndReportsAngular) {
  const HitMomentum central = sphere_hit_momentum(0.0, 0.0, "sphere_central");
  const HitMomentum off = sphere_hit_momentum(0.1, 0.5, "sphere_off_centre");
  std::printf("[ sphere ] central frictionless hit (%d contact steps): |ΔP|/|P0| %.1e, |ΔL|/|L0| %.1e about a fixed point; "
              "off-centre with μ = 0.5 (%d steps): %.1e, %.1e\n",
              central.contact_steps, central.p_drift, central.L_drift, off.contact_steps, off.p_drift, off.L_drift);
  EXPECT_GT(central.contact_steps, 0);
  EXPECT_GT(off.contact_steps, 0);
  EXPECT_LT(central.p_drift, 1e-12);
  EXPECT_LT(off.p_drift, 1e-12);
  EXPECT_LT(central.L_drift, 1e-9);
  // Off-centre the bar leaves spinning at a few rad/s, where the correction keeps |L| alone (the
  // solve's tilt of L stays): reported, and bounded where it measured 3.6e-7.
  EXPECT_LT(off.L_drift, 2e-6);
}

// A block on a plane tilted by θ about y, with μ = 0.5·1.0 (friction angle 26.6°): R_y(θ) takes
// the block's bottom face onto the plane n·x = 0.0005·… (it starts 0.5 mm above it).
std::string incline_scene(double theta_deg) {
  const double t = theta_deg * EIGEN_PI / 180.0;
  char buf[1024];
  std::snprintf(buf, sizeof buf,
                "[simulation]\ndt = 0.011111111111111112\n"
                "[[body]]\nname = \"block\"\nmesh = { box = [0.2, 0.2, 0.1], cells = [4, 4, 2], origin = [-0.1, -0.1, 0.0005] }\nmodes = 8\n"
                "[body.material]\nyoungs_modulus = 1e6\npoisson_ratio = 0.3\n"
                "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.0]]\n"
                "[body.initial]\nrotation_deg = [0, %.17g, 0]\n"
                "[body.contact]\nfriction = 0.5\n"
                "[[rigid]]\nname = \"slope\"\nshape = \"plane\"\nnormal = [%.17g, 0, %.17g]\nfriction = 1.0\n",
                theta_deg, std::sin(t), std::cos(t));
  return buf;
}

TEST(Contact, FrictionHoldsBelowTheFrictionAngleAndSlidesAbove) {
  const double mu = 0.5, g = 9.81, T = 1.0;
  for (double theta : {15.0, 40.0}) {
    auto w = world_from(incline_scene(theta), "incline_" + std::to_string(static_cast<int>(theta)));
    ASSERT_TRUE(w);
    const double t = theta * EIGEN_PI / 180.0;
    const Vec3 down_slope(std::cos(t), 0, -std::sin(t));  // the plane's normal is (sin, 0, cos)
    auto centre = [&] { return Vec3(w->positions(0).rowwise().mean()); };
    // Settle for 0.2 s, then measure the slide over 1 s.
    for (int s = 0; s < 18; ++s) ASSERT_TRUE(w->step().ok());
    const Vec3 c0 = centre();
    const double v0 = test::linear_momentum(*w).dot(down_slope) / w->registry().get<FemModel>(w->entity(0)).total_mass;
    for (int s = 0; s < 90; ++s) ASSERT_TRUE(w->step().ok()) << theta << "° step " << s;
    const double slid = (centre() - c0).dot(down_slope);
    const double a = std::max(0.0, g * (std::sin(t) - mu * std::cos(t)));
    const double expected = v0 * T + 0.5 * a * T * T;
    std::printf("[ incline %2.0f° ] slid %.4f m in 1 s (Coulomb: %.4f m)\n", theta, slid, expected);
    if (theta < 26.0) {
      EXPECT_LT(std::abs(slid), 0.005) << "the block slides below the friction angle";
    } else {
      EXPECT_NEAR(slid, expected, 0.15 * expected) << "sliding does not follow g(sin θ − μ cos θ)";
    }
  }
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// Attachments: the vertices in a box follow a rigid body. A full-space bar held at one end by a
// static box sags like the same bar pinned there; a two-domain bar whose end is attached to a
// moving dynamic box is dragged along, keeping the total momentum.
std::string attached_bar(bool dynamic) {
  return std::string("[simulation]\ndt = 0.011111111111111112\n") + (dynamic ? "gravity = [0, 0, 0]\n" : "") +
         "[[body]]\nname = \"bar\"\nmethod = \"" + (dynamic ? "multidomain" : "full") + "\"\nmesh = { box = [0.4, 0.1, 0.1], cells = [8, 2, 2], origin = [0, -0.05, 0.5] }\nmodes = 10\n"
         "[body.material]\nyoungs_modulus = 2e5\npoisson_ratio = 0.3\n"
         "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.2]]\n"
         "[body.contact]\nenabled = false\n"
         "[[body.attachments]]\nbox = [[-0.01, -1, -1], [0.051, 1, 2]]\nrigid = \"holder\"\n"
         "[[rigid]]\nname = \"holder\"\nshape = \"box\"\nhalf_extents = [0.05, 0.05, 0.05]\nposition = [-0.05, 0, 0.55]\n" +
         (dynamic ? "mass = 1.0\nvelocity = [0, 1.0, 0]\n" : "");
}

double worst_anchor_error(World& w, const std::vector<std::pair<int, Vec3>>& anchors) {
  const RigidStateRecord r = w.rigid_state(0).value();
  const Mat3X x = w.positions(0);
  double e = 0.0;
  for (const auto& [v, local] : anchors) e = std::max(e, (x.col(v) - (r.position + r.orientation * local)).norm());
  return e;
}

TEST(Contact, AttachedVerticesFollowTheirRigidBody) {
  for (bool dynamic : {false, true}) {
    auto w = world_from(attached_bar(dynamic), dynamic ? "attach_dynamic" : "attach_static");
    ASSERT_TRUE(w);
    // The attached vertices: x ≤ 0.05 (the box [−0.01, 0.051] in x).
    std::vector<std::pair<int, Vec3>> anchors;
    const Mat3X x0 = w->positions(0);
    const RigidStateRecord r0 = w->rigid_state(0).value();
    for (int k = 0; k < x0.cols(); ++k)
      if (x0(0, k) <= 0.051) anchors.emplace_back(k, r0.orientation.inverse() * (x0.col(k) - r0.position));
    ASSERT_EQ(anchors.size(), 18u);  // the planes x = 0 and x = 0.05, 3 × 3 vertices each
    const double mass = w->registry().get<FemModel>(w->entity(0)).total_mass;
    const Vec3 p0 = deformable_momentum(*w) + (dynamic ? 1.0 : 0.0) * r0.velocity;
    // The same bar pinned where it is attached (full space), for the static case.
    std::unique_ptr<World> pinned;
    if (!dynamic) {
      std::string text = attached_bar(false);
      text.replace(text.find("[[body.attachments]]"), std::string("[[body.attachments]]\nbox").size(), "[[body.pins]]\nbox");
      text.replace(text.find("rigid = \"holder\"\n"), std::string("rigid = \"holder\"\n").size(), "");
      pinned = world_from(text, "attach_pinned");
      ASSERT_TRUE(pinned);
    }
    const int tip = test::nearest_vertex(*w, Vec3(0.4, 0.05, 0.6));
    double worst = 0.0, drift = 0.0, tip_gap = 0.0, tip_drop = 0.0;
    for (int s = 0; s < 90; ++s) {
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << "step " << s << ": " << st.message;
      worst = std::max(worst, worst_anchor_error(*w, anchors));
      if (pinned) {
        ASSERT_TRUE(pinned->step().ok());
        const double z = w->positions(0)(2, tip), zp = pinned->positions(0)(2, tip);
        tip_gap = std::max(tip_gap, std::abs(z - zp));
        tip_drop = std::max(tip_drop, 0.6 - zp);
      }
      if (dynamic) drift = std::max(drift, (deformable_momentum(*w) + w->rigid_state(0)->velocity - p0).norm() / p0.norm());
    }
    const Vec3 com = w->positions(0).rowwise().mean();
    std::printf("[ attach %s ] worst anchor distance %.3g m; bar centre %.3f %.3f %.3f; momentum drift %.2e; "
                "tip vs pinned %.3g m of a %.3g m drop\n",
                dynamic ? "dynamic" : "static", worst, com.x(), com.y(), com.z(), drift, tip_gap, tip_drop);
    EXPECT_LT(worst, 1e-3);
    if (dynamic) {
      // Dragged along y: the bar and box share the initial momentum 1 kg·m/s.
      EXPECT_NEAR(com.y(), 1.0 / (1.0 + mass), 0.25 / (1.0 + mass));
      EXPECT_LT(drift, 1e-6);
    } else {
      EXPECT_GT(tip_drop, 0.05);              // it sags from the holder...
      EXPECT_LT(tip_gap, 0.01 * tip_drop);    // ...as the pinned bar does
    }
  }
}

}  // namespace
}  // namespace quilt

namespace quilt {
namespace {

// The contact list's capacity is reserved at creation (two per proxy): a landing that needs
// more is reported as StepFlag::ContactCapacityExceeded on that step, with the body named, and
// counted in WorldStats; a body with the capacity it was created with never reports it.
TEST(Contact, OutgrowingTheReservedContactCapacityIsReported) {
  for (bool shrink : {false, true}) {
    auto w = world_from(drop_scene("multidomain"), shrink ? "capacity_shrunk" : "capacity_kept");
    ASSERT_TRUE(w);
    if (shrink) std::vector<VertexContact>().swap(w->registry().get<StepForces>(w->entity(0)).contacts);
    int first_contact = -1, flagged_at = -1;
    for (int s = 0; s < 120 && first_contact < 0; ++s) {
      const StepStatus st = w->step();
      ASSERT_TRUE(st.ok()) << st.message;
      if (st.has(StepFlag::ContactCapacityExceeded) && flagged_at < 0) {
        flagged_at = s;
        EXPECT_NE(st.message.find("'block'"), std::string::npos) << st.message;
      }
      if (w->contact_count(0) > 0) first_contact = s;
    }
    ASSERT_GE(first_contact, 0) << "the block never landed";
    if (shrink) {
      EXPECT_EQ(flagged_at, first_contact);
      EXPECT_GE(w->stats().contact_overflow_steps, 1);
    } else {
      EXPECT_EQ(flagged_at, -1);
      EXPECT_EQ(w->stats().contact_overflow_steps, 0);
    }
  }
}

}  // namespace
}  // namespace quilt
