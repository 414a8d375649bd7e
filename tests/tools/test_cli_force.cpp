// tests/tools/test_cli_force.cpp: every subcommand that writes refuses an existing output without
// --force (exit 1, a message naming the file, the file untouched), never writes over one of its
// inputs even with --force, and overwrites with --force.
#include <doctest/doctest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "cli_util.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/core/npy.hpp>

namespace test_cli_force {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

const std::string kCkpt = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";

struct Row {
  const char* what;
  std::string args;  // {out} is the output to protect; {dir} the scratch folder
  std::string out;   // the protected file, relative to {dir}
  bool run_forced;   // also check that --force overwrites (cheap commands only)
};

std::string subst(std::string a, const std::string& dir, const std::string& out) {
  for (const auto& [k, v] : {std::pair<std::string, std::string>{"{out}", out}, {"{dir}", dir}})
    for (std::size_t p; (p = a.find(k)) != std::string::npos;) a.replace(p, k.size(), v);
  return a;
}

}  // namespace

TEST_CASE("--force: every writing subcommand refuses an existing output, and overwrites only with --force") {
  const fs::path dir = fs::temp_directory_path() / ("mneu_cli_force_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "orbit");
  const std::string d = dir.string();
  // Inputs: a model, rays, points, an SDF grid, a mesh pair.
  REQUIRE(run_cli("-q import " + kCkpt + " -o " + d + "/model.safetensors").status == 0);
  Tensorf rays(2, 6);
  rays << 0, 0, -3, 0, 0, 1, 0.1f, 0, -3, 0, 0, 1;
  write_npy(d + "/rays.npy", rays);
  Tensorf pts = Tensorf::Zero(3, 3);
  write_npy(d + "/pts.npy", pts);
  std::vector<float> grid(8 * 8 * 8);
  for (int i = 0; i < 8; ++i)
    for (int j = 0; j < 8; ++j)
      for (int k = 0; k < 8; ++k) grid[std::size_t((i * 8 + j) * 8 + k)] = std::hypot(i - 3.5f, j - 3.5f, k - 3.5f) - 2.5f;
  write_npy(d + "/grid.npy", grid.data(), {8, 8, 8});
  REQUIRE(run_cli("-q extract " + d + "/model.safetensors -o " + d + "/source.ply --res 24").status == 0);
  fs::copy_file(d + "/source.ply", d + "/target.ply");

  const std::vector<Row> rows = {
      {"import", "import " + kCkpt + " -o {out}", "imported.safetensors", true},
      {"train", "train builtin -o {out} --iters 1 --rays 16 --samples 4 --importance 4 --scene-views 2 --scene-size 8",
       "trained.safetensors", true},
      {"extract (model)", "extract {dir}/model.safetensors -o {out} --res 16", "mesh.ply", true},
      {"extract --grid", "extract --grid {dir}/grid.npy -o {out}", "grid.ply", true},
      {"extract --colors", "extract {dir}/model.safetensors -o {out} --res 16 --colors --views 2", "colors.ply", false},
      {"render --rays", "render {dir}/model.safetensors --rays {dir}/rays.npy -o {out}", "rendered.npy", true},
      {"render --orbit", "render {dir}/model.safetensors --orbit 1 --size 8x8 -o {dir}/orbit", "orbit/view_000.png", true},
      {"query", "query {dir}/model.safetensors --points {dir}/pts.npy -o {out}", "query.npy", true},
      {"edit", "edit {dir}/model.safetensors --source {dir}/source.ply --target {dir}/target.ply -o {out} --octree-depths 4 --iters-per-depth 1",
       "edited.safetensors", false},
      {"edit --metrics", "edit {dir}/model.safetensors --source {dir}/source.ply --target {dir}/target.ply -o {dir}/e2.safetensors "
                         "--metrics {out} --octree-depths 4 --iters-per-depth 1", "metrics.json", false},
  };
  for (const Row& row : rows) {
    CAPTURE(row.what);
    const std::string out = d + "/" + row.out;
    const std::string sentinel = std::string("not to be overwritten: ") + row.what;
    {
      std::ofstream f(out, std::ios::binary);
      f << sentinel;
    }
    const CliResult r = run_cli(subst(row.args, d, out));
    INFO(r.out);
    CHECK(r.status == 1);
    CHECK(r.out.find(out) != std::string::npos);
    CHECK(r.out.find("exists; pass --force") != std::string::npos);
    CHECK(read_file(out) == sentinel);
    if (row.run_forced) {
      const CliResult f = run_cli("-q " + subst(row.args, d, out) + " --force");
      INFO(f.out);
      CHECK(f.status == 0);
      CHECK(read_file(out) != sentinel);
    }
  }

  // --force never writes over an input.
  {
    const std::string before = read_file(d + "/target.ply");
    const CliResult r = run_cli("edit " + d + "/model.safetensors --source " + d + "/source.ply --target " + d +
                                "/target.ply -o " + d + "/target.ply --force --octree-depths 4 --iters-per-depth 1");
    INFO(r.out);
    CHECK(r.status == 1);
    CHECK(r.out.find("is also an input") != std::string::npos);
    CHECK(read_file(d + "/target.ply") == before);
    const CliResult r2 = run_cli("render " + d + "/model.safetensors --rays " + d + "/rays.npy -o " + d + "/rays.npy --force");
    CHECK(r2.status == 1);
    CHECK(r2.out.find("is also an input") != std::string::npos);
  }
  std::error_code ec;
  fs::remove_all(dir, ec);
}

}  // namespace test_cli_force
