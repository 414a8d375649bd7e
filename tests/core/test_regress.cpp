// tests/core/test_regress.cpp: inputs found by fuzzing (or written to probe the same limits) under
// tests/data/regress/<reader>/, each accepted or rejected with mneu::Error by the core readers; never a
// crash, another exception, or an allocation the file cannot back (tools/test_sanitize.sh runs this
// under ASan, whose allocator fails loudly on huge requests).
#include <doctest/doctest.h>

#include <filesystem>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/pickle.hpp>
#include <mneu/core/safetensors.hpp>
#include <mneu/core/torch_checkpoint.hpp>
#include "regress_util.hpp"

namespace test_regress {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

TEST_CASE("regressions: .npy inputs are accepted or rejected with mneu::Error") {
  CHECK(regress::each("npy", [](const std::string& p) { (void)parse_npy(read_file(p), p); }) > 0);
}

TEST_CASE("regressions: .npz inputs are accepted or rejected with mneu::Error") {
  regress::each("npz", [](const std::string& p) { (void)read_npz(p); });
}

TEST_CASE("regressions: pickles are accepted or rejected with mneu::Error") {
  CHECK(regress::each("pickle", [](const std::string& p) { (void)pickle::unpickle(read_file(p), p, "data.pkl"); }) > 0);
}

TEST_CASE("regressions: safetensors inputs are accepted or rejected with mneu::Error") {
  CHECK(regress::each("safetensors", [](const std::string& p) { (void)parse_safetensors(read_file(p), p); }) > 0);
}

TEST_CASE("regressions: PNG inputs are accepted or rejected with mneu::Error") {
  regress::each("png", [](const std::string& p) { (void)read_png(p); });
}

}  // namespace test_regress
