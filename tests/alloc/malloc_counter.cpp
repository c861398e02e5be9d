// Counts every heap allocation of the process while counting is on: malloc and its relatives
// are defined here, in the test executable, so calls from quilt, Eigen, CHOLMOD, Bullet, libgomp
// and the C++ runtime (operator new calls malloc) all come through, and forward to glibc's own.
#include "tests/alloc/malloc_counter.hpp"

#include <cstdio>

#include <execinfo.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <cstring>

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
}

namespace {
std::atomic<bool> g_counting{false};
std::atomic<long long> g_count{0};

// QUILT_ALLOC_TRACE=1: where the counted allocations come from, by call stack (a fixed table,
// so tracing itself allocates nothing), printed by stop_counting_allocations. For finding them.
constexpr int kDepth = 8, kSites = 512;
struct Site {
  void* frames[kDepth];
  int depth;
  long long count;
};
Site g_sites[kSites];
std::atomic<int> g_site_count{0};
bool g_trace = false;
thread_local bool t_in_trace = false;

void trace() {
  if (t_in_trace) return;
  t_in_trace = true;
  void* f[kDepth + 2];
  const int n = backtrace(f, kDepth + 2) - 2;
  if (n > 0) {
    const int count = g_site_count.load();
    int i = 0;
    for (; i < count; ++i)
      if (g_sites[i].depth == n && std::memcmp(g_sites[i].frames, f + 2, sizeof(void*) * n) == 0) break;
    if (i == count && count < kSites) {
      std::memcpy(g_sites[i].frames, f + 2, sizeof(void*) * n);
      g_sites[i].depth = n;
      g_sites[i].count = 0;
      g_site_count.store(count + 1);
    }
    if (i < kSites) ++g_sites[i].count;
  }
  t_in_trace = false;
}

inline void note() {
  if (g_counting.load(std::memory_order_relaxed)) {
    g_count.fetch_add(1, std::memory_order_relaxed);
    if (g_trace) trace();
  }
}
}  // namespace

extern "C" {
void* malloc(std::size_t n) {
  note();
  return __libc_malloc(n);
}
void* calloc(std::size_t k, std::size_t n) {
  note();
  return __libc_calloc(k, n);
}
void* realloc(void* p, std::size_t n) {
  note();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  note();
  return __libc_memalign(a, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  note();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  note();
  void* p = __libc_memalign(a, n);
  if (!p) return 12;  // ENOMEM
  *out = p;
  return 0;
}
}

namespace quilt::test {

void start_counting_allocations() {
  g_trace = std::getenv("QUILT_ALLOC_TRACE") != nullptr;
  if (g_trace) {
    void* f[2];
    backtrace(f, 2);  // loads the unwinder now, not while counting
  }
  g_site_count.store(0);
  g_count.store(0);
  g_counting.store(true);
}

long long stop_counting_allocations() {
  g_counting.store(false);
  if (g_trace) {
    const int n = g_site_count.load();
    char base[64];
    const int bl = std::snprintf(base, sizeof base, "base-probe %p\n", reinterpret_cast<void*>(&stop_counting_allocations));
    (void)!write(2, base, static_cast<std::size_t>(bl));
    std::sort(g_sites, g_sites + n, [](const Site& a, const Site& b) { return a.count > b.count; });
    for (int i = 0; i < std::min(n, 40); ++i) {
      char head[32];
      const int len = std::snprintf(head, sizeof head, "--- %lld\n", g_sites[i].count);
      (void)!write(2, head, static_cast<std::size_t>(len));
      backtrace_symbols_fd(g_sites[i].frames, g_sites[i].depth, 2);
    }
  }
  return g_count.load();
}

}  // namespace quilt::test
