#include <doctest/doctest.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <functional>
#include <stdexcept>
#include <vector>

#include <tbb/parallel_for.h>
#if defined(__x86_64__) || defined(__SSE__)
#include <xmmintrin.h>
#endif

#include <mneu/core/parallel.hpp>

namespace test_parallel {  // each test file in its own namespace: the suites are unity builds

TEST_CASE("parallel_chunks visits every chunk exactly once with fixed boundaries") {
  mneu::ThreadScope scope(2);
  std::vector<int> hits(10, 0);
  std::vector<std::size_t> begins(10, 99);
  mneu::parallel_chunks(1000, 100, [&](std::size_t b, std::size_t e, std::size_t c) {
    hits[c] += 1;
    begins[c] = b;
    CHECK(e - b == 100);
  });
  for (int c = 0; c < 10; ++c) {
    CHECK(hits[c] == 1);
    CHECK(begins[c] == std::size_t(c) * 100);
  }
}

#if defined(__x86_64__) || defined(__SSE__)
namespace {
constexpr unsigned kFtzDaz = 0x8040u;
unsigned modes() { return _mm_getcsr() & kFtzDaz; }
// Restores the test thread's MXCSR whatever a check does.
struct CsrGuard {
  unsigned saved = _mm_getcsr();
  ~CsrGuard() { _mm_setcsr(saved); }
};
// FTZ/DAZ as seen by every task of a plain TBB loop (no mneu code): the workers' own modes.
bool any_task_flushes() {
  std::atomic<bool> any{false};
  tbb::parallel_for(0, 64, [&](int) {
    if (modes() != 0) any = true;
  });
  return any;
}
}  // namespace

TEST_CASE("parallel_chunks with progress reports growing row counts, one call at a time, ending at n") {
  mneu::ThreadScope scope(2);
  std::vector<int> hits(11, 0);
  std::vector<std::int64_t> seen;
  std::atomic<int> inside{0};
  bool overlapped = false, wrong_total = false;
  mneu::parallel_chunks(
      1005, 100,
      [&](std::int64_t done, std::int64_t total) {
        if (inside.fetch_add(1) != 0) overlapped = true;
        seen.push_back(done);  // unsynchronised on purpose: the calls must not overlap
        if (total != 1005) wrong_total = true;
        inside.fetch_sub(1);
      },
      [&](std::size_t b, std::size_t e, std::size_t c) {
        hits[c] += 1;
        CHECK(b == c * 100);
        CHECK(e == std::min<std::size_t>(1005, b + 100));
      });
  for (int h : hits) CHECK(h == 1);
  CHECK(!overlapped);
  CHECK(!wrong_total);
  REQUIRE(seen.size() == 11);
  for (std::size_t k = 1; k < seen.size(); ++k) CHECK(seen[k] > seen[k - 1]);
  CHECK(seen.back() == 1005);
  // An empty progress is plain parallel_chunks.
  std::atomic<int> chunks{0};
  mneu::parallel_chunks(1005, 100, std::function<void(std::int64_t, std::int64_t)>{},
                        [&](std::size_t, std::size_t, std::size_t) { ++chunks; });
  CHECK(chunks == 11);
}

TEST_CASE("parallel_chunks runs its tasks with FTZ/DAZ and leaves every thread's modes as they were") {
  const CsrGuard guard;
  mneu::ThreadScope scope(2);
  for (const unsigned caller : {0u, kFtzDaz}) {  // a caller without the modes, and one that had set them
    CAPTURE(caller);
    _mm_setcsr((_mm_getcsr() & ~kFtzDaz) | caller);
    std::atomic<int> with_modes{0}, flushed{0};
    mneu::parallel_chunks(64, 1, [&](std::size_t, std::size_t, std::size_t) {
      if (modes() == kFtzDaz) ++with_modes;
      volatile float tiny = 1e-30f;
      if (tiny * 1e-10f == 0.f) ++flushed;  // the product is a denormal: flushed to zero
    });
    CHECK(with_modes == 64);
    CHECK(flushed == 64);
    CHECK(modes() == caller);
    mneu::parallel_chunks(10, 100, [&](std::size_t, std::size_t, std::size_t) { CHECK(modes() == kFtzDaz); });  // one chunk: on the caller
    CHECK(modes() == caller);
    if (caller == 0) CHECK_FALSE(any_task_flushes());  // the TBB workers were given back as they were
  }
}

TEST_CASE("the FP modes come back when a task throws") {
  const CsrGuard guard;
  _mm_setcsr(_mm_getcsr() & ~kFtzDaz);
  CHECK_THROWS_AS(mneu::parallel_chunks(8, 1, [&](std::size_t, std::size_t, std::size_t c) {
                    if (c == 3) throw std::runtime_error("task 3");
                  }),
                  std::runtime_error);
  CHECK(modes() == 0u);
  CHECK_FALSE(any_task_flushes());
}
#endif

TEST_CASE("the caller's task context reaches every task and each thread's own comes back") {
  mneu::ThreadScope scope(2);
  int a = 0;
  REQUIRE(mneu::task_context().numerics == nullptr);
  mneu::task_context().numerics = &a;
  std::atomic<int> seen{0};
  mneu::parallel_chunks(64, 1, [&](std::size_t, std::size_t, std::size_t) {
    if (mneu::task_context().numerics == &a) ++seen;
  });
  mneu::task_context().numerics = nullptr;
  CHECK(seen == 64);
  std::atomic<int> leaked{0};
  tbb::parallel_for(0, 64, [&](int) {
    if (mneu::task_context().numerics != nullptr) ++leaked;
  });
  CHECK(leaked == 0);
}

}  // namespace test_parallel
