// tests/mesh/test_regress.cpp: PLY and OBJ inputs found by fuzzing (or written to probe the same
// limits: huge counts, out-of-range indices, truncated bodies) under tests/data/regress/{ply,obj}/.
#include <doctest/doctest.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/mesh/obj.hpp>
#include <mneu/mesh/ply.hpp>
#include "regress_util.hpp"

namespace test_regress {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

TEST_CASE("regressions: PLY inputs are accepted or rejected with mneu::Error") {
  CHECK(regress::each("ply", [](const std::string& p) { (void)parse_ply(read_file(p), p); }) > 0);
}

TEST_CASE("regressions: OBJ inputs are accepted or rejected with mneu::Error") {
  CHECK(regress::each("obj", [](const std::string& p) { (void)parse_obj(read_file(p), p); }) > 0);
}

}  // namespace test_regress
