// for_each_index: a loop that runs as an OpenMP `parallel for` only when that can use more than
// one thread. libgomp allocates a thread team for every parallel region that runs on one thread
// (an `if(false)` clause, a region nested in another, OMP_NUM_THREADS=1) and frees it after,
// so such a region costs a malloc each time it is reached; a step must allocate nothing.
//
// Inside a StepTeam (step_team.hpp) both hand their loop to the team instead of opening a region.
#pragma once
#include <omp.h>

#include "quilt/engine/util/step_team.hpp"

namespace quilt {

/// True when a parallel region here would get more than one thread.
inline bool parallel_here(bool worth_it) { return worth_it && omp_get_max_threads() > 1 && !omp_in_parallel(); }

/// f(i) for i in [0, n): `schedule(static)` across threads when `parallel`, in order otherwise.
template <class F>
void for_each_index_static(int n, bool parallel, F&& f) {
  if (StepTeam* team = StepTeam::current(); parallel && team && !StepTeam::in_loop()) {
    team->loop(n, false, f);
  } else if (parallel_here(parallel)) {
#pragma omp parallel for schedule(static)
    for (int i = 0; i < n; ++i) f(i);
  } else {
    for (int i = 0; i < n; ++i) f(i);
  }
}

/// The same with `schedule(dynamic, 1)`: for a few uneven work items (domains, groups).
template <class F>
void for_each_index_dynamic(int n, bool parallel, F&& f) {
  if (StepTeam* team = StepTeam::current(); parallel && team && !StepTeam::in_loop()) {
    team->loop(n, true, f);
  } else if (parallel_here(parallel)) {
#pragma omp parallel for schedule(dynamic, 1)
    for (int i = 0; i < n; ++i) f(i);
  } else {
    for (int i = 0; i < n; ++i) f(i);
  }
}

}  // namespace quilt
