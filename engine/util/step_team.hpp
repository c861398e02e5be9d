// StepTeam: one OpenMP region for a whole step, its workers waiting between the step's parallel
// loops by spinning, not in libgomp's pool (issue 15, "one parallel region per step").
//
// Each stage opened its own region. Between two of them (the serial assembly and solve, about
// half a millisecond on the octopus) libgomp's workers outwait their spin and sleep, and the
// next region has to wake them: OMP_WAIT_POLICY=active, which spins for good, took 0.1 ms off
// the octopus's and armadillo_101k's steps on the 2-core machine. Spinning for good would cost a
// game's own threads between steps; the team's workers spin only inside the step it runs, and
// only kSpinMicroseconds at a time, then block on the loop word (a futex).
//
// A loop is cut into chunks that whoever is there claims: the calling thread claims them too,
// and waits only for chunks a worker has claimed and not finished. A worker that has lost its
// core to another process holds up nothing it has not started. (The first version gave each
// thread its own static chunk and waited for every worker: with two busy processes on the two
// cores the octopus's step took 4–19 ms against 3.5–4.8 with a region per stage.)
//
// Inside the team, for_each_index_static and for_each_index_dynamic hand their loop to it; a
// loop inside a loop (a body's domains inside the loop over bodies) runs on the thread that
// reached it, as a nested OpenMP region did. A static loop's chunks are OpenMP's
// `schedule(static)` ones for the team's thread count (the same ranges, claimed by whoever
// comes), a dynamic loop's single indices; nothing depends on which thread runs a chunk, so the
// bits are those of the per-stage regions.
#pragma once
#include <atomic>
#include <chrono>
#include <cstdint>
#include <exception>

#include <omp.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace quilt {

/// Range k of [0, n) cut into `chunks` as OpenMP's schedule(static) cuts it among that many
/// threads: ⌈n / chunks⌉ indices to the first n mod chunks ranges, ⌊n / chunks⌋ to the rest.
struct IndexRange {
  int begin = 0, end = 0;
};
inline IndexRange static_chunk(int n, int chunks, int k) {
  const int q = n / chunks, rem = n % chunks;
  const int begin = k * q + (k < rem ? k : rem);
  return {begin, begin + q + (k < rem ? 1 : 0)};
}

class StepTeam {
 public:
  /// How long a worker spins for the next loop before it blocks. The octopus's serial assembly
  /// and solve take about 0.5 ms.
  static constexpr int kSpinMicroseconds = 1000;
  /// How long the calling thread spins for claimed chunks to finish before it blocks.
  static constexpr int kJoinSpinMicroseconds = 50;

  /// The team the calling thread leads or works in, while it runs one.
  static StepTeam*& current() {
    thread_local StepTeam* team = nullptr;
    return team;
  }
  /// True while the calling thread runs one of a team's loop indices.
  static bool& in_loop() {
    thread_local bool flag = false;
    return flag;
  }

  /// body() on the calling thread with every other OpenMP thread of a fresh region waiting for
  /// its loops; body() alone where there is one thread, a region is already open, or a team
  /// already runs. An exception from body() is rethrown after the region (a loop index must
  /// not throw, as in an OpenMP loop).
  template <class Body>
  static void run(Body&& body) {
    if (omp_get_max_threads() <= 1 || omp_in_parallel() || current() != nullptr) {
      body();
      return;
    }
    StepTeam team;
    std::exception_ptr error;
#pragma omp parallel
    {
      if (omp_get_thread_num() == 0) {
        team.threads_ = omp_get_num_threads();
        current() = &team;
        try {
          body();
        } catch (...) {
          error = std::current_exception();
        }
        current() = nullptr;
        team.publish(kQuit, 0);
      } else {
        team.work_until_quit();
      }
    }
    if (error) std::rethrow_exception(error);
  }

  /// f(i) for i in [0, n) across the team, the caller taking its share; returns when all are done.
  template <class F>
  void loop(int n, bool dynamic, F& f) {
    if (n <= 0) return;
    n_ = n;
    ctx_ = &f;
    call_ = [](void* ctx, int i) { (*static_cast<F*>(ctx))(i); };
    const std::uint32_t epoch = publish(next_epoch(), dynamic ? n : (n < threads_ ? n : threads_));
    while (claim_and_run(epoch)) {
    }
    // The chunks others claimed: a short spin, then blocking on the count.
    using Clock = std::chrono::steady_clock;
    const Clock::time_point start = Clock::now();
    for (int spins = 1;; ++spins) {
      const int left = pending_.load(std::memory_order_acquire);
      if (left == 0) break;
      if (spins % 64 == 0 && Clock::now() - start > std::chrono::microseconds(kJoinSpinMicroseconds))
        pending_.wait(left, std::memory_order_acquire);
      else
        pause();
    }
  }

  int threads() const { return threads_; }

 private:
  // The loop word: its epoch (high 32 bits), the chunks claimed so far and the loop's chunk
  // count (16 bits each), so that a claim is one compare-and-swap that fails once the epoch moves.
  static constexpr std::uint32_t kQuit = 0xffffffffu;
  static constexpr int kCountBits = 16;
  static constexpr std::uint64_t kCountMask = (std::uint64_t{1} << kCountBits) - 1;
  static std::uint64_t word(std::uint32_t epoch, std::uint64_t claimed, std::uint64_t chunks) {
    return (std::uint64_t{epoch} << 32) | (claimed << kCountBits) | chunks;
  }

  static void pause() {
#if defined(__x86_64__) || defined(__i386__)
    _mm_pause();
#endif
  }

  std::uint32_t next_epoch() {
    epoch_ = epoch_ + 1 == kQuit ? 1 : epoch_ + 1;
    return epoch_;
  }

  // Publishes a loop of `chunks` (at most kCountMask; larger loops take several indices a chunk)
  // under `epoch`, and wakes blocked workers (no system call while none blocks).
  std::uint32_t publish(std::uint32_t epoch, int chunks) {
    if (static_cast<std::uint64_t>(chunks) > kCountMask) chunks = static_cast<int>(kCountMask);
    pending_.store(epoch == kQuit ? 0 : chunks, std::memory_order_relaxed);
    state_.store(word(epoch, 0, static_cast<std::uint64_t>(chunks)), std::memory_order_release);
    state_.notify_all();
    return epoch;
  }

  // Claims one chunk of the loop under `epoch` and runs it; false once none is left (or the
  // epoch has moved on).
  bool claim_and_run(std::uint32_t epoch) {
    std::uint64_t s = state_.load(std::memory_order_acquire);
    for (;;) {
      const std::uint64_t chunks = s & kCountMask, claimed = (s >> kCountBits) & kCountMask;
      if (static_cast<std::uint32_t>(s >> 32) != epoch || claimed >= chunks) return false;
      if (state_.compare_exchange_weak(s, word(epoch, claimed + 1, chunks), std::memory_order_acq_rel,
                                       std::memory_order_acquire)) {
        // The loop's fields are stable: the caller does not publish another loop before this
        // chunk is counted done.
        run_chunk(static_cast<int>(claimed), static_cast<int>(chunks));
        pending_.fetch_sub(1, std::memory_order_acq_rel);
        pending_.notify_one();
        return true;
      }
    }
  }

  // Chunk k of `chunks` (static_chunk's ranges: a dynamic loop has one index a chunk unless it
  // has more than kCountMask).
  void run_chunk(int k, int chunks) {
    const bool outer = !in_loop();
    in_loop() = true;
    const IndexRange r = static_chunk(n_, chunks, k);
    for (int i = r.begin; i < r.end; ++i) call_(ctx_, i);
    if (outer) in_loop() = false;
  }

  void work_until_quit() {
    current() = this;
    std::uint32_t seen = 0;
    for (;;) {
      // Spin for a new loop, the clock read every 256 spins, then block on the loop word.
      using Clock = std::chrono::steady_clock;
      const Clock::time_point start = Clock::now();
      std::uint64_t s;
      for (int spins = 1; static_cast<std::uint32_t>((s = state_.load(std::memory_order_acquire)) >> 32) == seen; ++spins) {
        if (spins % 256 == 0 && Clock::now() - start > std::chrono::microseconds(kSpinMicroseconds)) {
          state_.wait(s, std::memory_order_acquire);
          spins = 0;
        } else {
          pause();
        }
      }
      seen = static_cast<std::uint32_t>(s >> 32);
      if (seen == kQuit) break;
      while (claim_and_run(seen)) {
      }
    }
    current() = nullptr;
  }

  int threads_ = 1;
  std::uint32_t epoch_ = 0;  ///< the caller's, the last loop it published
  std::atomic<std::uint64_t> state_{0};
  std::atomic<int> pending_{0};
  // The loop, written by the caller before it publishes and read only under a claimed chunk.
  int n_ = 0;
  void* ctx_ = nullptr;
  void (*call_)(void*, int) = nullptr;
};

}  // namespace quilt
