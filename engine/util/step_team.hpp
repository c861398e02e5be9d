// StepTeam: one OpenMP region for a whole step, its workers waiting between the step's parallel
// loops by spinning, not in libgomp's pool (issue 15, "one parallel region per step").
//
// Each stage opened its own region. Between two of them (the serial assembly and solve, about
// half a millisecond on the octopus) libgomp's workers outwait their spin and sleep, and the
// next region has to wake them: OMP_WAIT_POLICY=active, which spins for good, took 0.1 ms off
// the octopus's and armadillo_101k's steps on the 2-core machine. Spinning for good would cost a
// game's own threads between steps; the team's workers spin only inside the step it runs, and
// only kSpinMicroseconds at a time: a longer serial part (a contact pass) finds them blocked on
// the loop counter (a futex), as are workers that share their cores with other processes.
//
// Inside the team, for_each_index_static and for_each_index_dynamic hand their loop to it; a
// loop inside a loop (a body's domains inside the loop over bodies) runs on the thread that
// reached it, as a nested OpenMP region did. A loop's chunks are the same as OpenMP's
// `schedule(static)` for the same thread count, and nothing else depends on which thread runs an
// index, so the bits are those of the per-stage regions.
#pragma once
#include <atomic>
#include <chrono>
#include <exception>
#include <thread>

#include <omp.h>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace quilt {

class StepTeam {
 public:
  /// How long a worker spins for the next loop before it blocks. The octopus's serial assembly
  /// and solve take about 0.5 ms.
  static constexpr int kSpinMicroseconds = 2000;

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
  /// already runs. An exception from body() is rethrown after the region.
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
      const int t = omp_get_thread_num();
      if (t == 0) {
        team.threads_ = omp_get_num_threads();  // read by the workers only after a job's epoch
        current() = &team;
        try {
          body();
        } catch (...) {
          error = std::current_exception();
        }
        current() = nullptr;
        team.quit_.store(true, std::memory_order_relaxed);
        team.epoch_.fetch_add(1, std::memory_order_release);  // the quit, as a last epoch
        team.epoch_.notify_all();
      } else {
        team.work_until_quit(t);
      }
    }
    if (error) std::rethrow_exception(error);
  }

  /// f(i) for i in [0, n) across the team, the caller taking its share; returns when all are done.
  template <class F>
  void loop(int n, bool dynamic, F& f) {
    n_ = n;
    dynamic_ = dynamic;
    ctx_ = &f;
    call_ = [](void* ctx, int i) { (*static_cast<F*>(ctx))(i); };
    next_.store(0, std::memory_order_relaxed);
    done_.store(0, std::memory_order_relaxed);
    epoch_.fetch_add(1, std::memory_order_release);
    epoch_.notify_all();  // (no system call while no worker blocks)
    share(0);
    // The workers' shares are as long as this thread's: a spin, yielding where it lasts.
    for (int spins = 0; done_.load(std::memory_order_acquire) != threads_ - 1; ++spins) {
      if (spins > 4096) std::this_thread::yield();
      pause();
    }
  }

  int threads() const { return threads_; }

 private:
  static void pause() {
#if defined(__x86_64__) || defined(__i386__)
    _mm_pause();
#endif
  }

  void share(int t) {
    in_loop() = true;
    if (dynamic_) {
      for (int i; (i = next_.fetch_add(1, std::memory_order_relaxed)) < n_;) call_(ctx_, i);
    } else {
      // schedule(static)'s chunks: ⌈n / T⌉ to the first n mod T threads, ⌊n / T⌋ to the rest.
      const int q = n_ / threads_, rem = n_ % threads_;
      const int begin = t * q + (t < rem ? t : rem), end = begin + q + (t < rem ? 1 : 0);
      for (int i = begin; i < end; ++i) call_(ctx_, i);
    }
    in_loop() = false;
  }

  void work_until_quit(int t) {
    current() = this;
    unsigned seen = 0;
    for (;;) {
      // Spin for the next epoch, the clock read every 256 spins, then block on it.
      using Clock = std::chrono::steady_clock;
      const Clock::time_point start = Clock::now();
      unsigned e;
      for (int spins = 1; (e = epoch_.load(std::memory_order_acquire)) == seen; ++spins) {
        if (spins % 256 == 0 && Clock::now() - start > std::chrono::microseconds(kSpinMicroseconds)) {
          epoch_.wait(seen, std::memory_order_acquire);
          spins = 0;
          continue;
        }
        pause();
      }
      seen = e;
      if (quit_.load(std::memory_order_relaxed)) break;  // ordered by the epoch's acquire
      share(t);
      done_.fetch_add(1, std::memory_order_acq_rel);
    }
    current() = nullptr;
  }

  int threads_ = 1;
  std::atomic<unsigned> epoch_{0};
  std::atomic<int> next_{0}, done_{0};
  std::atomic<bool> quit_{false};
  int n_ = 0;
  bool dynamic_ = false;
  void* ctx_ = nullptr;
  void (*call_)(void*, int) = nullptr;
};

}  // namespace quilt
