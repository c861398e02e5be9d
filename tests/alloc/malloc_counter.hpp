// Heap allocations counted process-wide between start and stop (tests/alloc/malloc_counter.cpp).
#pragma once

namespace quilt::test {

void start_counting_allocations();
long long stop_counting_allocations();  ///< allocations since start (every thread)

}  // namespace quilt::test
