// StepStatus: what happened in one step (STYLE §4: numerical failure is reported, not printed).
#pragma once
#include <cstdint>
#include <string>

namespace quilt {

enum class StepFlag : std::uint32_t {
  None = 0,
  NonFiniteState = 1u << 0,       ///< a position or velocity became NaN/inf: step rolled back
  FactorizationFailed = 1u << 1,  ///< the linear solve failed: step rolled back
  NewtonNotConverged = 1u << 2,   ///< Newton hit its iteration cap above tolerance (kept)
  ElementsClamped = 1u << 3,      ///< an invertibility clamp was active in some element (kept)
  MaxSubStepsReached = 1u << 4,   ///< the fixed-step clock dropped time (frame too slow)
  EnergyJump = 1u << 5,           ///< energy grew beyond the bound: step rolled back
  EventRefused = 1u << 6,         ///< a scene event (a cut) was refused: the step did not run
  /// More contacts than the capacity reserved at creation (two per contact proxy, three per
  /// attached vertex): the body's contact list grew, allocating once (kept; the new capacity holds)
  ContactCapacityExceeded = 1u << 7,
};

/// Flags for a step plus a message naming the system and body at fault when it failed.
struct StepStatus {
  std::uint32_t flags = 0;
  std::string message;  ///< empty when ok

  bool has(StepFlag f) const { return (flags & static_cast<std::uint32_t>(f)) != 0; }
  void set(StepFlag f) { flags |= static_cast<std::uint32_t>(f); }
  /// Failures roll the state back; warnings (not converged, clamped) do not.
  bool failed() const {
    constexpr std::uint32_t kFatal = static_cast<std::uint32_t>(StepFlag::NonFiniteState) |
                                     static_cast<std::uint32_t>(StepFlag::FactorizationFailed) |
                                     static_cast<std::uint32_t>(StepFlag::EnergyJump) |
                                     static_cast<std::uint32_t>(StepFlag::EventRefused);
    return (flags & kFatal) != 0;
  }
  bool ok() const { return !failed(); }
  /// Merge another status into this one (first failure message wins).
  void merge(const StepStatus& o) {
    if (message.empty() && !o.message.empty()) message = o.message;
    flags |= o.flags;
  }
};

}  // namespace quilt
