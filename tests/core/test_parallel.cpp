#include <doctest/doctest.h>
#include <vector>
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

}  // namespace test_parallel
