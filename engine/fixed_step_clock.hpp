// FixedStepClock: turns variable frame times into a whole number of fixed physics steps of h,
// with a per-frame cap and an interpolation alpha (STYLE §8; the Bullet stepSimulation scheme).
#pragma once
#include <cmath>

#include "quilt/engine/error.hpp"

namespace quilt {

/// Optional helper for game loops; World::step() itself always takes exactly one step.
///
///   FixedStepClock clock(1.0 / 120, 4);
///   auto tick = clock.advance(frame_seconds);
///   for (int i = 0; i < tick.steps; ++i) world.step();
///   render(lerp(previous, current, tick.alpha));
class FixedStepClock {
 public:
  /// h > 0 [s], max_substeps >= 1 (both asserted).
  FixedStepClock(double h, int max_substeps) : h_(h), max_substeps_(max_substeps) {
    QUILT_ASSERT(h > 0 && std::isfinite(h), "FixedStepClock: h must be positive and finite");
    QUILT_ASSERT(max_substeps >= 1, "FixedStepClock: max_substeps must be >= 1");
  }

  struct Tick {
    int steps = 0;              ///< fixed steps of h to take this frame, in [0, max_substeps]
    double alpha = 0;           ///< leftover accumulator / h, in [0, 1): interpolation weight
    bool dropped_time = false;  ///< the cap was hit and whole steps of time were discarded
  };

  /// Adds frame_dt [s] to the accumulator and takes out as many whole steps as fit.
  /// A negative or non-finite frame_dt counts as 0 (a clock glitch must not poison the state).
  Tick advance(double frame_dt) {
    if (!std::isfinite(frame_dt) || frame_dt < 0) frame_dt = 0;
    accumulator_ += frame_dt;

    // Frame times are often exact multiples of h (1/60 vs 1/120) that round to just under
    // the multiple; the relative slack counts those as whole steps instead of carrying a
    // near-h remainder into the next frame.
    constexpr double kSlack = 1e-9;
    const double whole = std::floor(accumulator_ / h_ + kSlack);

    Tick tick;
    if (whole > max_substeps_) {
      tick.steps = max_substeps_;
      tick.dropped_time = true;
      // Keep only the fractional part: the whole steps beyond the cap are lost (the frame was
      // too slow to simulate in real time), and the remainder stays < h. fmod is exact, where
      // subtracting whole * h would lose everything to rounding after a huge frame_dt.
      accumulator_ = std::fmod(accumulator_, h_);
      if (accumulator_ >= h_ * (1 - kSlack)) accumulator_ = 0;  // that one was counted whole
    } else {
      tick.steps = static_cast<int>(whole);
      accumulator_ -= tick.steps * h_;
    }
    if (accumulator_ < 0) accumulator_ = 0;  // the slack can overshoot by a rounding error

    tick.alpha = accumulator_ / h_;
    if (tick.alpha >= 1.0) tick.alpha = std::nextafter(1.0, 0.0);
    return tick;
  }

  double h() const { return h_; }
  int max_substeps() const { return max_substeps_; }
  /// Time [s] not yet consumed by a step, in [0, h).
  double accumulator() const { return accumulator_; }
  /// Forgets accumulated time (after a pause or a scene reload).
  void reset() { accumulator_ = 0; }

 private:
  double h_;
  int max_substeps_;
  double accumulator_ = 0;
};

}  // namespace quilt
