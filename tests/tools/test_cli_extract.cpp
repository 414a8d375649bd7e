#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include <mneu/mesh/ply.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_cli_extract {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;

namespace {
fs::path tmpdir() { return test_fixtures::suite_dir("cli_extract"); }
}  // namespace

TEST_CASE("mneu extract --grid turns an SDF volume into a closed mesh") {
  const fs::path d = tmpdir();
  test_fixtures::sphere_npy(d, 40);
  const std::string out = (d / "s.ply").string();
  fs::remove(out);
  auto r = run_cli("extract --grid " + (d / "s.npy").string() + " -o " + out);
  CHECK(r.status == 0);
  const mneu::Mesh m = mneu::read_ply(out);
  const auto t = mneu::topology_report(m.V, m.F);
  CHECK(t.watertight);
  CHECK(t.euler == 2);
  // The output exists now: a second run without --force refuses and leaves it alone.
  const auto before = fs::file_size(out);
  auto r2 = run_cli("extract --grid " + (d / "s.npy").string() + " -o " + out + " --bounds -2,-2,-2,2,2,2");
  CHECK(r2.status == 1);
  CHECK(r2.out.find("--force") != std::string::npos);
  CHECK(fs::file_size(out) == before);
}

TEST_CASE("mneu extract on an octree refined by a mesh is watertight and reports node counts") {
  const fs::path d = tmpdir();
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  const std::string src = (d / "src.ply").string(), oct = (d / "oct.ply").string();
  fs::remove(src);
  fs::remove(oct);
  REQUIRE(run_cli("extract " + model + " -o " + src + " --res 48 -q").status == 0);
  auto r = run_cli("extract " + model + " -o " + oct + " --octree-depth 6 --octree-from " + src);
  CHECK(r.status == 0);
  CHECK(r.out.find("nodes") != std::string::npos);
  const mneu::Mesh m = mneu::read_ply(oct);
  CHECK(mneu::topology_report(m.V, m.F).watertight);
}

TEST_CASE("mneu extract rejects bad input and bad usage with the right status") {
  const fs::path d = tmpdir();
  CHECK(run_cli("extract --grid " + (d / "missing.npy").string() + " -o " + (d / "x.ply").string()).status == 1);
  CHECK(run_cli("extract --grid a.npy -o x.ply --bounds 1,2,3").status == 2);
  CHECK(run_cli("extract -o x.ply").status == 2);  // neither a model nor a grid
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  CHECK(run_cli("extract " + model + " -o " + (d / "y.ply").string() + " --octree-depth 6").status == 2);
  CHECK_FALSE(fs::exists(d / "y.ply"));
}

TEST_CASE("mneu edit --mode geometry moves the model's surface onto the edited mesh and writes metrics") {
  const fs::path d = tmpdir();
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  const std::string src = (d / "esrc.ply").string(), out = (d / "edited.safetensors").string(),
                    met = (d / "m.json").string(), tgt = (d / "s.ply").string();
  for (const auto& f : {src, out, met}) fs::remove(f);
  REQUIRE(run_cli("extract " + model + " -o " + src + " --res 40 -q").status == 0);
  if (!fs::exists(tgt)) REQUIRE(run_cli("extract --grid " + (d / "s.npy").string() + " -o " + tgt).status == 0);
  auto r = run_cli("edit " + model + " --source " + src + " --target " + tgt + " -o " + out +
                   " --octree-depths 5,6 --iters-per-depth 20 --metrics-views 1 --metrics-size 16 --metrics " + met);
  CHECK(r.status == 0);
  CHECK(r.out.find("added") != std::string::npos);  // the edit summary is printed first
  REQUIRE(fs::exists(met));
  std::ifstream in(met);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto num = [&](const std::string& key) {
    const auto p = text.find("\"" + key + "\": ");
    return std::stod(text.substr(p + key.size() + 4));
  };
  CHECK(num("chamfer_after") * 5 < num("chamfer_before"));
  // --mode colour is --mode color: a colour edit, refused here since the target has no vertex colours.
  const CliResult c = run_cli("edit " + model + " --source " + src + " --target " + tgt + " -o " + out + " --force --mode colour");
  CHECK(c.status == 1);
  CHECK(c.out.find("has no vertex colours") != std::string::npos);
  CHECK(run_cli("edit " + model + " --source " + src + " --target " + tgt + " -o " + out + " --mode paint").status == 2);
}

}  // namespace test_cli_extract
