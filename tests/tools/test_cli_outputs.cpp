// tests/tools/test_cli_outputs.cpp: every writing command checks its outputs and reads its inputs before
// any long work. Each case below asks for work that takes minutes to hours (a 4096^3 extraction, 10^6
// training iterations, thousands of views, geometry edits at octree depth 11); a bad output name or a
// bad input must fail at once with nothing written, so each case also bounds the time a generous 15 s
// (sanitizer builds included; a plain build takes a fraction of a second). An extension must match what
// the command writes (exit 2), a parent that is a file is an error (exit 1), a missing parent folder is
// created.
#include <doctest/doctest.h>

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>

#include "cli_util.hpp"
#include <mneu/core/npy.hpp>

namespace test_cli_outputs {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;

namespace {

const std::string kData = std::string(MNEU_TEST_DATA);
const std::string kModel = kData + "/models/scene_small.safetensors";
const std::string kCkpt = kData + "/neus/ckpt_001000.pth";

std::string subst(std::string a, const Scratch& s) {
  for (std::size_t p; (p = a.find("{d}")) != std::string::npos;) a.replace(p, 3, s.dir.string());
  return a;
}

// Files under the scratch folder (recursively), to prove nothing was written.
std::size_t count_files(const fs::path& d) {
  std::size_t n = 0;
  for (const auto& e : fs::recursive_directory_iterator(d))
    if (e.is_regular_file()) ++n;
  return n;
}

struct Case {
  const char* what;
  std::string args;
  int status;
  std::string expect;
};

}  // namespace

TEST_CASE("outputs are checked before any work: wrong extensions, parents that are files, inputs as outputs") {
  const Scratch s("outputs");
  { std::ofstream(s / "file.txt") << "a file, not a folder"; }
  mneu::write_npy(s / "rays.npy", mneu::Tensorf(mneu::Tensorf::Ones(3, 6)));
  mneu::write_npy(s / "pts.npy", mneu::Tensorf(mneu::Tensorf::Zero(3, 3)));
  REQUIRE(run_cli("-q extract " + kModel + " -o " + s / "source.ply --res 16").status == 0);
  { std::ofstream(s / "jobs.jsonl") << "{\"id\": \"a\", \"argv\": [\"info\", \"" + kModel + "\"]}\n"; }
  const std::string big = " --res 4096 --full";  // hours of grid evaluation if it ran
  const std::string edit = "edit " + kModel + " --source {d}/source.ply --target {d}/source.ply --octree-depths 11 "
                           "--iters-per-depth 100000";  // hours of optimisation if it ran
  const std::string grad = "grad " + kModel + " --source {d}/source.ply --target {d}/source.ply --octree-depth 11";
  const std::vector<Case> cases = {
      {"import -o .ply", "import " + kCkpt + " -o {d}/m.ply", 2, "must end in .safetensors (.ply is a mesh)"},
      {"import -o .pth", "import " + kCkpt + " -o {d}/m.pth", 2, "must end in .safetensors"},
      {"import parent is a file", "import " + kCkpt + " -o {d}/file.txt/m.safetensors", 1, "is a file, not a folder"},
      {"train -o .ply", "train builtin -o {d}/m.ply --iters 1000000", 2, "must end in .safetensors"},
      {"train parent is a file", "train builtin -o {d}/file.txt/m.safetensors --iters 1000000", 1, "is a file"},
      {"train missing dataset", "train {d}/no_such_dataset -o {d}/m.safetensors --iters 1000000", 1, "no_such_dataset"},
      {"extract -o .stl", "extract " + kModel + " -o {d}/m.stl" + big, 2, "must end in .ply or .obj"},
      {"extract -o .safetensors", "extract " + kModel + " -o {d}/m.safetensors" + big, 2, "(.safetensors is a model)"},
      {"extract parent is a file", "extract " + kModel + " -o {d}/file.txt/m.ply" + big, 1, "is a file, not a folder"},
      {"extract -o = input", "extract " + kModel + " -o {d}/source.ply --octree-depth 12 --octree-from {d}/source.ply "
                             "--force", 1, "is also an input"},
      {"extract missing dataset", "extract " + kModel + " -o {d}/m.ply --colors --dataset {d}/no_such" + big, 1, "no_such"},
      {"extract model is a mesh", "extract {d}/source.ply -o {d}/m.ply" + big, 1, "is a PLY mesh, not a model"},
      {"render --rays -o .png", "render " + kModel + " --rays {d}/rays.npy -o {d}/out.png", 2, "must end in .npy"},
      {"render --orbit -o x.png", "render " + kModel + " --orbit 5000 --size 2000x2000 -o {d}/views.png", 2,
       "writes a folder of images there"},
      {"render --orbit -o file", "render " + kModel + " --orbit 5000 --size 2000x2000 -o {d}/file.txt", 1,
       "exists and is not a folder"},
      {"render --dataset missing", "render " + kModel + " --dataset {d}/no_such -o {d}/views", 1, "no_such"},
      {"query -o .txt", "query " + kModel + " --points {d}/pts.npy -o {d}/q.txt", 2, "must end in .npy"},
      {"motion -o file", "motion " + kModel + " --source {d}/source.ply --target {d}/source.ply --orbit 5000 --size "
                         "2000x2000 -o {d}/file.txt", 1, "exists and is not a folder"},
      {"motion missing pose", "motion " + kModel + " --source {d}/source.ply --target {d}/posed.ply --orbit 5000 --size "
                              "2000x2000 -o {d}/motion", 1, "posed.ply"},
      {"edit -o .ply", edit + " -o {d}/e.ply", 2, "must end in .safetensors (.ply is a mesh)"},
      {"edit parent is a file", edit + " -o {d}/file.txt/e.safetensors", 1, "is a file, not a folder"},
      {"edit --metrics .txt", edit + " -o {d}/e.safetensors --metrics {d}/m.txt", 2, "must end in .json"},
      {"edit missing target", "edit " + kModel + " --source {d}/source.ply --target {d}/edited.ply -o {d}/e.safetensors "
                              "--octree-depths 11", 1, "edited.ply"},
      {"edit missing dataset", edit + " --mode both --dataset {d}/no_such -o {d}/e.safetensors", 1, "no_such"},
      {"edit model is a mesh", "edit {d}/source.ply --source {d}/source.ply --target {d}/source.ply -o {d}/e.safetensors",
       1, "is a PLY mesh, not a model"},
      {"grad -o .safetensors", grad + " -o {d}/g.safetensors", 2, "must end in .ply or .obj"},
      {"grad -o = input", grad + " -o {d}/source.ply --force", 1, "is also an input"},
      {"grad --trace parent is a file", grad + " -o {d}/g.ply --trace {d}/file.txt/t.txt", 1, "is a file, not a folder"},
      {"demo -o file", "demo -o {d}/file.txt --octree-depths 11 --iters-per-depth 100000", 1, "exists and is not a folder"},
      {"demo model is a mesh", "demo --model {d}/source.ply -o {d}/demo", 1, "is a PLY mesh, not a model"},
      {"batch missing manifest", "batch {d}/no_such.jsonl -o {d}/runs", 1, "no_such.jsonl"},
      {"batch -o file", "batch {d}/jobs.jsonl -o {d}/file.txt", 1, "exists and is not a folder"},
      {"bench train -o .ply", "bench train --iters 1000000 -o {d}/m.ply", 2, "must end in .safetensors"},
  };
  const std::size_t files_before = count_files(s.dir);
  for (const Case& c : cases) {
    CAPTURE(c.what);
    const auto t0 = std::chrono::steady_clock::now();
    const CliResult r = run_cli(subst(c.args, s));
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    INFO(r.out);
    CHECK(r.status == c.status);
    CHECK(r.out.find(c.expect) != std::string::npos);
    CHECK(r.out.rfind("mneu: ", 0) == 0);
    CHECK(secs < 15.0);
    CHECK(count_files(s.dir) == files_before);
  }
  CHECK_FALSE(fs::exists(s / "views.png"));
  CHECK_FALSE(fs::exists(s / "motion"));
  CHECK_FALSE(fs::exists(s / "demo"));
  CHECK_FALSE(fs::exists(s / "runs"));
}

TEST_CASE("a missing parent folder of an output is created, once every check has passed") {
  const Scratch s("outputs");
  CHECK(run_cli("-q import " + kCkpt + " -o " + s / "new/deeper/m.safetensors").status == 0);
  CHECK(fs::exists(s / "new/deeper/m.safetensors"));
  CHECK(run_cli("-q extract " + kModel + " -o " + s / "meshes/m.ply --res 16").status == 0);
  CHECK(fs::exists(s / "meshes/m.ply"));
  CHECK(run_cli("-q render " + kModel + " --orbit 1 --size 8x8 -o " + s / "views/a").status == 0);
  CHECK(fs::exists(s / "views/a/view_000.png"));
  // A failure after the checks (no surface at this threshold) writes no file.
  const CliResult r = run_cli("-q extract " + kModel + " -o " + s / "nothing/m.ply --res 16 --threshold 5");
  CHECK(r.status == 1);
  CHECK_FALSE(fs::exists(s / "nothing/m.ply"));
}

}  // namespace test_cli_outputs
