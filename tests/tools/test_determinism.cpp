// tests/tools/test_determinism.cpp: the CLI's outputs are byte-identical for --threads 1 and --threads 2
// (extraction with and without colours, orbit renders, training steps, a geometry edit). Each case runs
// the same command twice into two scratch folders and compares every file byte for byte.
#include <doctest/doctest.h>

#include <unistd.h>

#include <filesystem>

#include "cli_util.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/mesh/mesh.hpp>

namespace test_determinism {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

const std::string kCkpt = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";

// A scratch folder with t1/ and t2/, one per thread count.
struct ThreadScratch : Scratch {
  explicit ThreadScratch(const std::string& tag) : Scratch("determinism_" + tag) {
    fs::create_directories(dir / "t1");
    fs::create_directories(dir / "t2");
  }
};

// Runs `args` (with {out} replaced by the thread count's folder) for 1 and 2 threads; returns both folders.
void run_both(const ThreadScratch& s, const std::string& args) {
  for (int t : {1, 2}) {
    std::string a = args;
    const std::string key = "{out}", out = (s.dir / ("t" + std::to_string(t))).string();
    for (std::size_t p; (p = a.find(key)) != std::string::npos;) a.replace(p, key.size(), out);
    const CliResult r = run_cli("--threads " + std::to_string(t) + " -q " + a);
    INFO(a);
    INFO(r.out);
    REQUIRE(r.status == 0);
  }
}

// Every file of t1 exists in t2 with the same bytes (and the other way round); returns the file count.
int compare_folders(const ThreadScratch& s) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(s.dir / "t1")) {
    const fs::path other = s.dir / "t2" / e.path().filename();
    INFO(e.path().filename().string());
    REQUIRE(fs::exists(other));
    CHECK(read_file(e.path().string()) == read_file(other.string()));
    ++n;
  }
  int m = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(s.dir / "t2")) ++m;
  CHECK(m == n);
  return n;
}

}  // namespace

TEST_CASE("determinism: mneu extract, with and without --colors, is byte-identical for 1 and 2 threads") {
  const ThreadScratch s("extract");
  run_both(s, "extract " + kCkpt + " -o {out}/plain.ply --res 40");
  run_both(s, "extract " + kCkpt + " -o {out}/full.ply --res 24 --full");
  run_both(s, "extract " + kCkpt + " -o {out}/colors.ply --res 32 --colors --views 3");
  CHECK(compare_folders(s) == 3);
  CHECK(read_mesh((s.dir / "t1" / "colors.ply").string()).has_colors());
}

TEST_CASE("determinism: mneu render --orbit (PNG and EXR) is byte-identical for 1 and 2 threads") {
  const ThreadScratch s("render");
  run_both(s, "render " + kCkpt + " --orbit 2 --size 24x16 --samples 16 --importance 16 --exr -o {out}");
  CHECK(compare_folders(s) == 6);  // view_000.png, _depth.exr, _normal.exr per view
}

TEST_CASE("determinism: a few training iterations are byte-identical for 1 and 2 threads (model and Adam state)") {
  const ThreadScratch s("train");
  run_both(s, "train builtin -o {out}/m.safetensors --iters 3 --rays 64 --samples 8 --importance 8 --scene-views 3 "
              "--scene-size 16 --checkpoint-every 0");
  CHECK(compare_folders(s) == 2);
}

TEST_CASE("determinism: a short geometry edit is byte-identical for 1 and 2 threads") {
  const ThreadScratch s("edit");
  const std::string src = (s.dir / "source.ply").string(), tgt = (s.dir / "target.ply").string();
  REQUIRE(run_cli("-q extract " + kCkpt + " -o " + src + " --res 32").status == 0);
  Mesh m = read_mesh(src);
  REQUIRE(m.V.rows() > 0);
  // The edit: vertices in the top part pushed outwards along z.
  const float zmax = m.V.col(2).maxCoeff(), zmin = m.V.col(2).minCoeff();
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (m.V(i, 2) > zmin + 0.7f * (zmax - zmin)) m.V(i, 2) += 0.1f * (zmax - zmin);
  write_mesh(tgt, m);
  run_both(s, "edit " + kCkpt + " --source " + src + " --target " + tgt +
                  " -o {out}/edited.safetensors --octree-depths 5 --iters-per-depth 3 --metrics {out}/metrics.json"
                  " --metrics-views 1 --metrics-size 16");
  CHECK(compare_folders(s) == 2);
}

}  // namespace test_determinism
