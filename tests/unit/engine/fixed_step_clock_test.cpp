// FixedStepClock: whole steps per frame, fractional accumulation, the substep cap, alpha range.
#include "quilt/engine/fixed_step_clock.hpp"

#include <gtest/gtest.h>

#include <limits>

namespace quilt {
namespace {

TEST(FixedStepClock, SixtyHertzFramesGiveTwoStepsOf120) {
  FixedStepClock clock(1.0 / 120, 8);
  for (int frame = 0; frame < 600; ++frame) {
    const FixedStepClock::Tick t = clock.advance(1.0 / 60);
    ASSERT_EQ(t.steps, 2) << "frame " << frame;
    EXPECT_FALSE(t.dropped_time);
    EXPECT_LT(t.alpha, 1e-6);
  }
}

TEST(FixedStepClock, AccumulatesFractionalFrames) {
  FixedStepClock clock(0.01, 4);
  FixedStepClock::Tick t = clock.advance(0.004);
  EXPECT_EQ(t.steps, 0);
  EXPECT_NEAR(t.alpha, 0.4, 1e-12);
  t = clock.advance(0.004);
  EXPECT_EQ(t.steps, 0);
  EXPECT_NEAR(clock.accumulator(), 0.008, 1e-15);
  t = clock.advance(0.004);
  EXPECT_EQ(t.steps, 1);
  EXPECT_NEAR(t.alpha, 0.2, 1e-9);

  // Over many odd frames, steps taken * h tracks the total time to within one step.
  FixedStepClock c2(1.0 / 120, 100);
  int steps = 0;
  double total = 0;
  for (int i = 0; i < 1000; ++i) {
    const double dt = 0.007 + 0.003 * (i % 7);
    total += dt;
    steps += c2.advance(dt).steps;
  }
  EXPECT_NEAR(steps * c2.h() + c2.accumulator(), total, 1e-9);
}

TEST(FixedStepClock, CapDropsTime) {
  FixedStepClock clock(0.01, 3);
  const FixedStepClock::Tick t = clock.advance(0.105);  // 10.5 steps' worth
  EXPECT_EQ(t.steps, 3);
  EXPECT_TRUE(t.dropped_time);
  EXPECT_LT(clock.accumulator(), clock.h());
  EXPECT_GE(t.alpha, 0.0);
  EXPECT_LT(t.alpha, 1.0);
  // The next normal frame is unaffected by the dropped backlog.
  const FixedStepClock::Tick next = clock.advance(0.01);
  EXPECT_LE(next.steps, 2);
  EXPECT_FALSE(next.dropped_time);

  FixedStepClock huge(0.01, 2);
  const FixedStepClock::Tick h = huge.advance(1e300);
  EXPECT_EQ(h.steps, 2);
  EXPECT_TRUE(h.dropped_time);
  EXPECT_LT(huge.accumulator(), huge.h());
}

TEST(FixedStepClock, BadFrameTimesCountAsZero) {
  FixedStepClock clock(0.01, 4);
  clock.advance(0.005);
  for (double bad : {-1.0, std::numeric_limits<double>::quiet_NaN(),
                     std::numeric_limits<double>::infinity(),
                     -std::numeric_limits<double>::infinity()}) {
    const FixedStepClock::Tick t = clock.advance(bad);
    EXPECT_EQ(t.steps, 0);
    EXPECT_FALSE(t.dropped_time);
    EXPECT_NEAR(clock.accumulator(), 0.005, 1e-15);
  }
}

TEST(FixedStepClock, AlphaStaysInUnitInterval) {
  FixedStepClock clock(1.0 / 90, 5);
  for (int i = 0; i < 5000; ++i) {
    const double dt = 0.001 * (1 + (i * 7919) % 37);
    const FixedStepClock::Tick t = clock.advance(dt);
    ASSERT_GE(t.alpha, 0.0);
    ASSERT_LT(t.alpha, 1.0);
    ASSERT_GE(t.steps, 0);
    ASSERT_LE(t.steps, 5);
    ASSERT_LT(clock.accumulator(), clock.h());
  }
}

}  // namespace
}  // namespace quilt
