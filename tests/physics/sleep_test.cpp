// Sleeping (issue 18, [body.sleep]): a body at rest with what rests on it leaves the step, and
// wakes in the very step something reaches it. Each test compares the sleeping run with the
// same scene never sleeping (the contact must be found in the same step, the motion after
// waking must match it to well under a millimetre) or with free fall once its support goes.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>

#include "quilt/components/fem_model.hpp"
#include "quilt/engine/ecs/registry.hpp"
#include "quilt/world.hpp"
#include "tests/support/domain_scenes.hpp"
#include "tests/support/test_meshes.hpp"

namespace quilt {
namespace {

std::unique_ptr<World> world_from(const std::string& text, const std::string& name, bool sleep,
                                  const std::string& body = "block") {
  return test::world_from_toml(text, "sleep/" + name, {"body." + body + ".sleep.enabled=" + (sleep ? "true" : "false")});
}

// A soft 0.4 × 0.2 × 0.1 m block in two domains resting on a static platform box (the top at
// z = 0), a plane far below, and whatever `extra` adds.
std::string block_scene(const std::string& extra) {
  return "[simulation]\ndt = 0.011111111111111112\n"
         "[[body]]\nname = \"block\"\nmethod = \"multidomain\"\n"
         "mesh = { box = [0.4, 0.2, 0.1], cells = [8, 4, 2], origin = [-0.2, -0.1, 0.0005] }\nmodes = 8\n"
         "[body.material]\nyoungs_modulus = 1e5\npoisson_ratio = 0.3\n"
         "[body.damping]\nalpha = 2.0\n"
         "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, 0.0]]\n"
         "[[rigid]]\nname = \"platform\"\nshape = \"box\"\nhalf_extents = [1.0, 1.0, 0.05]\nposition = [0, 0, -0.05]\n"
         "[[rigid]]\nname = \"floor\"\nshape = \"plane\"\nnormal = [0, 0, 1]\noffset = -2.0\n" + extra;
}

Vec3 centre(World& w) {
  const VecX& m = w.registry().get<FemModel>(w.entity(0)).vertex_mass;
  return w.positions(0) * m / m.sum();
}

int steps_until_asleep(World& w, int limit) {
  for (int s = 0; s < limit; ++s) {
    const StepStatus st = w.step();
    EXPECT_TRUE(st.ok()) << st.message;
    if (w.asleep(0)) return s + 1;
  }
  return -1;
}

bool touches(const World& w, int rigid) {
  std::vector<ContactPoint> c(static_cast<std::size_t>(w.contact_count(0)));
  w.contacts(0, c);
  for (const ContactPoint& p : c)
    if (p.rigid == rigid) return true;
  return false;
}

// The block falls asleep; `intruder` (a rigid body of the scene, held still until then) is set
// moving by `start`; the sleeping run must find the contact in the step the never-sleeping run
// does and follow it to within 1 mm.
// `start` sets the intruder going (or adds it) and returns its rigid index.
void expect_wakes_in_the_step_it_is_reached(const std::string& extra, const std::string& intruder,
                                            const std::function<int(World&)>& start, const char* what) {
  auto sleepy = world_from(block_scene(extra), "reach_" + intruder, true);
  auto awake = world_from(block_scene(extra), "reach_awake_" + intruder, false);
  ASSERT_TRUE(sleepy && awake);
  const int settle = steps_until_asleep(*sleepy, 600);
  ASSERT_GT(settle, 0) << "the block never fell asleep";
  for (int s = 0; s < settle; ++s) ASSERT_TRUE(awake->step().ok());
  EXPECT_FALSE(awake->asleep(0));
  const Mat3X rest_sleepy = sleepy->positions(0), rest_awake = awake->positions(0);
  const int rigid = start(*sleepy);
  ASSERT_EQ(start(*awake), rigid);
  // A sleeping step costs nothing of the body: at most its two sleep stages run.
  int first_sleepy = -1, first_awake = -1;
  double worst = 0.0;
  for (int s = 0; s < 90; ++s) {
    const StepStatus a = sleepy->step(), b = awake->step();
    ASSERT_TRUE(a.ok()) << "step " << s << " (sleeping run): " << a.message;
    ASSERT_TRUE(b.ok()) << "step " << s << " (never-sleeping run): " << b.message;
    if (first_sleepy < 0 && touches(*sleepy, rigid)) first_sleepy = s;
    if (first_awake < 0 && touches(*awake, rigid)) first_awake = s;
    worst = std::max(worst, (sleepy->positions(0) - awake->positions(0)).colwise().norm().maxCoeff());
  }
  const double frozen = (rest_sleepy - rest_awake).colwise().norm().maxCoeff();
  std::printf("%s: asleep after %d steps (%.2f s); first contact at step %d asleep run, %d never-sleeping run; "
              "largest vertex distance between the runs %.2e m after the event (%.2e m when it fell asleep)\n",
              what, settle, settle / 90.0, first_sleepy, first_awake, worst, frozen);
  EXPECT_FALSE(sleepy->asleep(0));
  ASSERT_GE(first_awake, 0) << "the intruder never reached the block";
  EXPECT_EQ(first_sleepy, first_awake);
  EXPECT_LT(worst, 1e-3);
}

// A ball thrown down at it, added once it sleeps (a dynamic body added above a sleeping one
// wakes nothing by itself: it is still out of reach).
TEST(Sleep, ASleepingBodyWakesInTheStepItIsHitFromAbove) {
  expect_wakes_in_the_step_it_is_reached(
      "", "ball",
      [](World& w) {
        RigidDesc ball;
        ball.name = "ball";
        ball.shape = RigidShape::Sphere;
        ball.radius = 0.04;
        ball.mass = 0.3;
        ball.position = Vec3(0.05, 0.0, 0.4);
        ball.velocity = Vec3(0.0, 0.0, -1.0);
        Warnings warnings;
        const bool was = w.asleep(0);
        auto r = w.add_rigid(ball, warnings);
        EXPECT_TRUE(r.ok());
        EXPECT_EQ(w.asleep(0), was) << "a ball out of reach woke the block";
        return r.ok() ? r.value() : -1;
      },
      "hit from above");
}

TEST(Sleep, ASleepingBodyWakesInTheStepSomethingSlidesIntoIt) {
  expect_wakes_in_the_step_it_is_reached(
      "[[rigid]]\nname = \"pusher\"\nshape = \"box\"\nhalf_extents = [0.05, 0.05, 0.04]\nposition = [0.5, 0, 0.045]\n"
      "kinematic = true\n",
      "pusher",
      [](World& w) {
        const int r = w.find_rigid("pusher");
        EXPECT_TRUE(w.move_kinematic(r, Vec3(-0.6, 0, 0), Vec3::Zero()).ok());
        return r;
      },
      "slid into");
}

// Its support removed, a sleeping block falls at once: after t its centre has dropped ½gt²
// (it is free: nothing else touches it), not a step later.
TEST(Sleep, ASleepingBodyFallsTheStepItsSupportIsRemoved) {
  auto w = world_from(block_scene(""), "support", true);
  ASSERT_TRUE(w);
  ASSERT_GT(steps_until_asleep(*w, 600), 0);
  const Vec3 c0 = centre(*w);
  ASSERT_TRUE(w->remove_rigid(w->find_rigid("platform")).ok());
  EXPECT_FALSE(w->asleep(0)) << "removing the support must wake the block at once";
  const int steps = 18;
  for (int s = 0; s < steps; ++s) ASSERT_TRUE(w->step().ok());
  const double h = w->settings().dt, t = steps * h, alpha = 2.0, g = 9.81;
  // The mass centre of a free body under gravity and mass-proportional damping, stepped by
  // backward Euler from rest: v_n = (v_{n−1} + h g) / (1 + hα), z drops by h v_n a step (the
  // elastic forces are internal and cancel).
  double v = 0.0, drop = 0.0;
  for (int s = 0; s < steps; ++s) {
    v = (v + h * g) / (1.0 + h * alpha);
    drop += h * v;
  }
  const double fell = c0.z() - centre(*w).z();
  std::printf("support removed: the mass centre fell %.6f m in %.3f s (backward Euler with α = 2/s: %.6f m; "
              "undamped ½gt² %.5f m)\n", fell, t, drop, 0.5 * g * t * t);
  EXPECT_NEAR(fell, drop, 1e-6 * drop);
}

// A sleeping body's state (asleep, its island, its stillness clock) is part of WorldState: a
// world restored from it sleeps too, and both step to the same bits.
TEST(Sleep, SleepIsPartOfTheStateAndRestoresBitForBit) {
  const std::string extra =
      "[[rigid]]\nname = \"crate\"\nshape = \"box\"\nhalf_extents = [0.05, 0.05, 0.03]\nposition = [0, 0, 0.135]\nmass = 0.3\n";
  auto a = world_from(block_scene(extra), "restore_a", true);
  auto b = world_from(block_scene(extra), "restore_b", true);
  ASSERT_TRUE(a && b);
  ASSERT_GT(steps_until_asleep(*a, 900), 0);
  const WorldState st = a->state();
  ASSERT_TRUE(st.bodies[0].asleep);
  ASSERT_EQ(st.bodies[0].island, std::vector<int>{a->find_rigid("crate")}) << "the crate resting on it sleeps with it";
  ASSERT_TRUE(b->restore(st).ok());
  EXPECT_TRUE(b->asleep(0));
  EXPECT_EQ(b->stats().sleeping_bodies, 0);  // stats count after a step
  for (int s = 0; s < 20; ++s) {
    ASSERT_TRUE(a->step().ok());
    ASSERT_TRUE(b->step().ok());
  }
  EXPECT_TRUE(a->asleep(0));
  EXPECT_EQ(a->stats().sleeping_bodies, 1);
  const RigidStateRecord ca = a->rigid_state(a->find_rigid("crate")).value();
  EXPECT_EQ(ca.velocity.norm(), 0.0) << "the crate sleeps: Bullet does not integrate it";
  // A user force wakes it, in both worlds alike.
  ASSERT_TRUE(a->apply_vertex_force(0, 0, Vec3(0, 0, 5.0)).ok());
  ASSERT_TRUE(b->apply_vertex_force(0, 0, Vec3(0, 0, 5.0)).ok());
  EXPECT_FALSE(a->asleep(0));
  for (int s = 0; s < 20; ++s) {
    ASSERT_TRUE(a->step().ok());
    ASSERT_TRUE(b->step().ok());
  }
  EXPECT_TRUE((a->positions(0).array() == b->positions(0).array()).all());
  EXPECT_TRUE(a->rigid_state(0).value().position == b->rigid_state(0).value().position);
}

// Removing a sleeping body wakes what rests on it: the crate falls.
TEST(Sleep, RemovingASleepingBodyLetsWhatRestsOnItFall) {
  const std::string extra =
      "[[rigid]]\nname = \"crate\"\nshape = \"box\"\nhalf_extents = [0.05, 0.05, 0.03]\nposition = [0, 0, 0.135]\nmass = 0.3\n";
  auto w = world_from(block_scene(extra), "remove_body", true);
  ASSERT_TRUE(w);
  ASSERT_GT(steps_until_asleep(*w, 900), 0);
  const int crate = w->find_rigid("crate");
  const double z0 = w->rigid_state(crate).value().position.z();
  ASSERT_TRUE(w->remove_body(0).ok());
  for (int s = 0; s < 10; ++s) ASSERT_TRUE(w->step().ok());
  // Free fall for 10 steps (Bullet's symplectic Euler): g h² · 55.
  const double h = w->settings().dt;
  EXPECT_NEAR(z0 - w->rigid_state(crate).value().position.z(), 9.81 * h * h * 55.0, 1e-3);
}

// The scene (box_on_hammock): the box comes to rest on the sheet and both fall asleep
// together; a second box dropped beside it a second later wakes the hammock in the step it
// lands. What sleeping changes is the freeze alone: the sleeping run then equals, bit for bit, a
// never-sleeping world started from its frozen state, and that state is within a fraction of a
// millimetre of the never-sleeping run's. (How far the runs drift apart after the landing is
// printed, not bounded: a 10 µm nudge of the resting box moves a never-sleeping run by up to
// 27 mm, depending on where the second box lands — the boxes' sliding and tipping amplify
// any difference.)
TEST(Sleep, BoxOnHammockSleepsAndASecondBoxWakesIt) {
  const std::string mesh = std::string(QUILT_SOURCE_DIR) + "/assets/meshes/mat40x40/mat40x40.msh";
  const std::string text =
      "[simulation]\ndt = 0.011111111111111112\nbake_dir = \"" + test::scratch_dir("sleep/hammock_bakes") + "\"\n"
      "[[body]]\nname = \"hammock\"\nmesh = \"" + mesh + "\"\nmodes = 20\n"
      "[body.initial]\nrotation_deg = [90, 0, 0]\ntranslation = [0, 0, 0.6]\n"
      "[body.material]\nyoungs_modulus = 3e5\npoisson_ratio = 0.3\n"
      "[body.damping]\nalpha = 0.5\n"
      "[body.cubature]\ndomain = \"optimized\"\ninterface = \"uniform\"\n"
      "[body.domains]\nmethod = \"planes\"\nplanes = [[1, 0, 0, -0.3], [1, 0, 0, -0.1], [1, 0, 0, 0.1], [1, 0, 0, 0.3]]\n"
      "[[body.pins]]\nbox = [[-0.501, -1, -1], [-0.49, 1, 2]]\n"
      "[[body.pins]]\nbox = [[0.49, -1, -1], [0.501, 1, 2]]\n"
      "[[rigid]]\nname = \"box\"\nshape = \"box\"\nhalf_extents = [0.1, 0.1, 0.05]\nposition = [0, 0, 0.8]\n"
      "rotation_deg = [0, 0, 20]\nmass = 2.0\n";
  auto sleepy = world_from(text, "hammock", true, "hammock");
  auto awake = world_from(text, "hammock_awake", false, "hammock");
  ASSERT_TRUE(sleepy && awake);
  int settle = -1;
  for (int s = 0; s < 1200 && settle < 0; ++s) {
    ASSERT_TRUE(sleepy->step().ok());
    ASSERT_TRUE(awake->step().ok());
    if (sleepy->asleep(0)) settle = s + 1;
  }
  ASSERT_GT(settle, 0) << "the hammock never fell asleep";
  EXPECT_EQ(sleepy->stats().sleeping_bodies, 1);
  EXPECT_EQ(sleepy->state().bodies[0].island, std::vector<int>{0}) << "the box sleeps with it";
  const double frozen = (sleepy->positions(0) - awake->positions(0)).colwise().norm().maxCoeff();
  // Stay asleep a while (nothing moves: the box sleeps in Bullet too).
  for (int s = 0; s < 90; ++s) {
    ASSERT_TRUE(sleepy->step().ok());
    ASSERT_TRUE(awake->step().ok());
  }
  EXPECT_TRUE(sleepy->asleep(0));
  EXPECT_EQ(sleepy->rigid_state(0).value().velocity.norm(), 0.0);
  const double drift = (sleepy->positions(0) - awake->positions(0)).colwise().norm().maxCoeff();
  // The never-sleeping world started from the frozen state (as if it had never slept).
  auto resumed = world_from(text, "hammock_resumed", false, "hammock");
  ASSERT_TRUE(resumed);
  {
    WorldState frozen_state = sleepy->state();
    frozen_state.bodies[0].asleep = false;
    frozen_state.bodies[0].island.clear();
    ASSERT_TRUE(resumed->restore(frozen_state).ok());
  }
  RigidDesc second;
  second.name = "second";
  second.shape = RigidShape::Box;
  second.half_extents = Vec3(0.06, 0.06, 0.04);
  second.mass = 1.0;
  second.position = Vec3(0.25, 0.0, 0.6);
  Warnings warnings;
  ASSERT_TRUE(sleepy->add_rigid(second, warnings).ok());
  ASSERT_TRUE(awake->add_rigid(second, warnings).ok());
  ASSERT_TRUE(resumed->add_rigid(second, warnings).ok());
  int first_sleepy = -1, first_awake = -1;
  double worst = 0.0, worst_resumed = 0.0;
  for (int s = 0; s < 180; ++s) {
    ASSERT_TRUE(sleepy->step().ok());
    ASSERT_TRUE(awake->step().ok());
    ASSERT_TRUE(resumed->step().ok());
    worst_resumed = std::max(worst_resumed, (sleepy->positions(0) - resumed->positions(0)).cwiseAbs().maxCoeff());
    if (first_sleepy < 0 && touches(*sleepy, 1)) first_sleepy = s;
    if (first_awake < 0 && touches(*awake, 1)) first_awake = s;
    worst = std::max(worst, (sleepy->positions(0) - awake->positions(0)).colwise().norm().maxCoeff());
  }
  std::printf("box on hammock: asleep after %d steps (%.2f s), %.2e m from the never-sleeping run then and %.2e m a "
              "second later; the second box lands at step %d (never-sleeping run: %d); afterwards the sleeping run "
              "differs from the never-sleeping one by at most %.2e m, from the one resumed from its frozen state by "
              "%.2e m\n",
              settle, settle / 90.0, frozen, drift, first_sleepy, first_awake, worst, worst_resumed);
  ASSERT_GE(first_awake, 0);
  EXPECT_EQ(first_sleepy, first_awake);
  EXPECT_LT(drift, 5e-4);
  EXPECT_EQ(worst_resumed, 0.0);
}

}  // namespace
}  // namespace quilt
