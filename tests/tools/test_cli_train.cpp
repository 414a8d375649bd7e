// mneu train builtin and mneu bench train train the same model (the shipped demo model was made by the
// benchmark, tests/data/models/README.md), and the benchmark reports held-out PSNR rows.
#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "cli_util.hpp"

namespace test_cli_train {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;

namespace {
std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}
}  // namespace

TEST_CASE("mneu bench train -o writes the same model bytes as mneu train builtin with the same options") {
  const fs::path d = fs::temp_directory_path() / "mneu_test_cli_train";
  fs::remove_all(d);
  fs::create_directories(d);
  const std::string common = " --iters 4 --rays 16 --samples 4 --importance 4 --up-steps 2 --lr 2e-3";
  const auto a = run_cli("--threads 1 -q train builtin -o " + (d / "a.safetensors").string() + common +
                         " --scene-views 3 --scene-size 12");
  INFO(a.out);
  REQUIRE(a.status == 0);
  const auto b = run_cli("--threads 2 bench train -o " + (d / "b.safetensors").string() + common +
                         " --views 3 --size 12 --eval-views 1 --eval-every 2 --json");
  INFO(b.out);
  REQUIRE(b.status == 0);
  CHECK(b.out.find("\"masked_psnr\"") != std::string::npos);
  CHECK(b.out.find("\"full_psnr\"") != std::string::npos);
  const std::string ma = slurp(d / "a.safetensors"), mb = slurp(d / "b.safetensors");
  REQUIRE(ma.size() > 1000);
  CHECK(ma == mb);
  // and a different learning rate gives a different model (the comparison can fail)
  const auto c = run_cli("--threads 1 -q train builtin -o " + (d / "c.safetensors").string() +
                         " --iters 4 --rays 16 --samples 4 --importance 4 --up-steps 2 --lr 1e-3 --scene-views 3 --scene-size 12");
  REQUIRE(c.status == 0);
  CHECK(slurp(d / "c.safetensors") != ma);
  fs::remove_all(d);
}

}  // namespace test_cli_train
