// StepTeam (engine/util/step_team.hpp): the loops handed to it run every index once, in
// OpenMP's static chunks, nested loops stay on their thread, and a step's exception leaves it.
#include "quilt/engine/util/step_team.hpp"

#include <gtest/gtest.h>
#include <omp.h>

#include <atomic>
#include <stdexcept>
#include <vector>

#include "quilt/engine/util/parallel.hpp"

namespace quilt {
namespace {

// Two threads for the test whatever OMP_NUM_THREADS says (the machine may have one core: the
// team then only interleaves, which the checks below do not mind).
class TwoThreads {
 public:
  TwoThreads() : saved_(omp_get_max_threads()) { omp_set_num_threads(2); }
  ~TwoThreads() { omp_set_num_threads(saved_); }

 private:
  int saved_;
};

TEST(StepTeam, EveryIndexRunsOnceInBothSchedules) {
  const TwoThreads threads;
  for (const int n : {0, 1, 2, 3, 17, 1000}) {
    std::vector<std::atomic<int>> runs_static(static_cast<std::size_t>(n)), runs_dynamic(static_cast<std::size_t>(n));
    int threads_seen = 0;
    StepTeam::run([&] {
      ASSERT_NE(StepTeam::current(), nullptr);
      threads_seen = StepTeam::current()->threads();
      for (int pass = 0; pass < 3; ++pass) {  // the same team for several loops, as a step's stages
        for_each_index_static(n, true, [&](int i) { runs_static[static_cast<std::size_t>(i)].fetch_add(1); });
        for_each_index_dynamic(n, true, [&](int i) { runs_dynamic[static_cast<std::size_t>(i)].fetch_add(1); });
      }
    });
    EXPECT_EQ(threads_seen, 2);
    for (int i = 0; i < n; ++i) {
      EXPECT_EQ(runs_static[static_cast<std::size_t>(i)].load(), 3) << "n = " << n << ", i = " << i;
      EXPECT_EQ(runs_dynamic[static_cast<std::size_t>(i)].load(), 3) << "n = " << n << ", i = " << i;
    }
    EXPECT_EQ(StepTeam::current(), nullptr);
  }
}

TEST(StepTeam, StaticChunksAreOpenMPsRangesEachOnOneThread) {
  const TwoThreads threads;
  // OpenMP's schedule(static) ranges for two threads; in the team whoever comes claims a range,
  // but each range runs whole, in order, on one thread (what a per-chunk partial sum needs).
  for (const int n : {1, 5, 8, 101}) {
    std::vector<int> openmp(static_cast<std::size_t>(n), -1), team(static_cast<std::size_t>(n), -1);
    std::vector<int> order(static_cast<std::size_t>(n), -1);
#pragma omp parallel for schedule(static) num_threads(2)
    for (int i = 0; i < n; ++i) openmp[static_cast<std::size_t>(i)] = omp_get_thread_num();
    std::atomic<int> tick{0};
    StepTeam::run([&] {
      for_each_index_static(n, true, [&](int i) {
        team[static_cast<std::size_t>(i)] = omp_get_thread_num();
        order[static_cast<std::size_t>(i)] = tick.fetch_add(1);
      });
    });
    for (int i = 1; i < n; ++i) {
      const auto k = static_cast<std::size_t>(i);
      if (openmp[k] != openmp[k - 1]) continue;  // a new range starts at i
      EXPECT_EQ(team[k], team[k - 1]) << "n = " << n << ", i = " << i;
      EXPECT_GT(order[k], order[k - 1]) << "n = " << n << ", i = " << i;
    }
  }
}

TEST(StepTeam, ManyShortLoopsInARowRunEachIndexOnce) {
  // Loops of fewer indices than claims in flight, back to back: a worker late for one loop
  // must find its claim refused (the epoch moved), not run an index of the next one twice.
  const TwoThreads threads;
  std::vector<std::atomic<int>> runs(3);
  StepTeam::run([&] {
    for (int pass = 0; pass < 2000; ++pass) {
      for_each_index_dynamic(3, true, [&](int i) { runs[static_cast<std::size_t>(i)].fetch_add(1); });
      for_each_index_static(1, true, [&](int i) { runs[static_cast<std::size_t>(i)].fetch_add(1); });
    }
  });
  EXPECT_EQ(runs[0].load(), 4000);
  EXPECT_EQ(runs[1].load(), 2000);
  EXPECT_EQ(runs[2].load(), 2000);
}

TEST(StepTeam, ALoopInsideALoopStaysOnItsThread) {
  const TwoThreads threads;
  std::vector<int> outer_thread(8, -1), inner_thread(8 * 16, -1);
  StepTeam::run([&] {
    for_each_index_dynamic(8, true, [&](int i) {
      outer_thread[static_cast<std::size_t>(i)] = omp_get_thread_num();
      EXPECT_TRUE(StepTeam::in_loop());
      for_each_index_static(16, true, [&](int j) { inner_thread[static_cast<std::size_t>(16 * i + j)] = omp_get_thread_num(); });
    });
  });
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 16; ++j)
      EXPECT_EQ(inner_thread[static_cast<std::size_t>(16 * i + j)], outer_thread[static_cast<std::size_t>(i)]);
  EXPECT_FALSE(StepTeam::in_loop());
}

TEST(StepTeam, WithoutASecondThreadTheStepRunsAlone) {
  const int saved = omp_get_max_threads();
  omp_set_num_threads(1);
  bool ran = false;
  StepTeam::run([&] {
    ran = true;
    EXPECT_EQ(StepTeam::current(), nullptr);
    int sum = 0;
    for_each_index_static(10, true, [&](int i) { sum += i; });  // serial: no race on sum
    EXPECT_EQ(sum, 45);
  });
  omp_set_num_threads(saved);
  EXPECT_TRUE(ran);
}

TEST(StepTeam, AnExceptionLeavesTheRegionAndTheTeam) {
  const TwoThreads threads;
  EXPECT_THROW(StepTeam::run([&] {
                 for_each_index_static(4, true, [](int) {});
                 throw std::runtime_error("step failed");
               }),
               std::runtime_error);
  EXPECT_EQ(StepTeam::current(), nullptr);
  // And the next team runs as usual.
  std::atomic<int> count{0};
  StepTeam::run([&] { for_each_index_dynamic(100, true, [&](int) { count.fetch_add(1); }); });
  EXPECT_EQ(count.load(), 100);
}

TEST(StepTeam, NoTeamInsideAnOpenRegion) {
  const TwoThreads threads;
  int inside = -1;
#pragma omp parallel num_threads(2)
  {
#pragma omp master
    StepTeam::run([&] { inside = StepTeam::current() == nullptr ? 0 : 1; });
  }
  EXPECT_EQ(inside, 0);
}

}  // namespace
}  // namespace quilt
