// tests/tools/test_cli_render.cpp: render's camera choices (--cameras, an orbit about any axis with --orbit-up),
// a view rendered in blocks with a progress line (the same pixels as one call), and --json on the
// commands that write (import, train, extract, render).
#include <doctest/doctest.h>

#include <unistd.h>

#include <filesystem>
#include <regex>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>

namespace test_cli_render {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;
using nlohmann::json;

namespace {

const std::string kModel = std::string(MNEU_TEST_DATA) + "/models/scene_small.safetensors";
const std::string kCkpt = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
const std::string kCheap = " --samples 8 --importance 0";  // the renderer's work, cut for tests

json run_json(const std::string& args) {
  const CliResult r = run_cli(args);
  INFO(r.out);
  REQUIRE(r.status == 0);
  // stdout holds the JSON; notes and progress (stderr) come before it.
  const auto p = r.out.find("{\n");
  REQUIRE(p != std::string::npos);
  return json::parse(r.out.substr(p));
}

}  // namespace

TEST_CASE("render --cameras picks views by index and names the files after them; a bad index is bad usage") {
  const Scratch s("render_cams");
  const json j = run_json("render " + kModel + " --orbit 6 --cameras 1,4-5 --size 8x6 --json -o " + s / "v" + kCheap);
  REQUIRE(j["views"].size() == 3);
  CHECK(j["views"][0]["camera"] == 1);
  CHECK(j["views"][2]["camera"] == 5);
  for (const char* f : {"v/view_001.png", "v/view_004.png", "v/view_005.png"}) CHECK(fs::exists(s / f));
  CHECK_FALSE(fs::exists(s / "v/view_000.png"));
  CHECK(read_png(s / "v/view_004.png").width == 8);
  const CliResult bad = run_cli("render " + kModel + " --orbit 6 --cameras 2,6 -o " + s / "w");
  CHECK(bad.status == 2);
  CHECK(bad.out.find("index 6 does not exist") != std::string::npos);
  CHECK_FALSE(fs::exists(s / "w"));
}

TEST_CASE("render --orbit --orbit-up circles the given axis: every camera at the same height along it, that axis up") {
  const Scratch s("render_up");
  for (const std::string axis : {"z", "y", "-y", "x", "-z"}) {
    CAPTURE(axis);
    const json j = run_json("render " + kModel + " --orbit 5 --orbit-up " + axis + " --elevation 30 --size 4x4 --json -o " +
                            s / ("o" + axis) + kCheap);
    Eigen::Vector3d u = Eigen::Vector3d::Zero();
    u[axis.back() - 'x'] = axis[0] == '-' ? -1 : 1;
    for (const auto& v : j["views"]) {
      const Eigen::Vector3d eye(v["eye"][0], v["eye"][1], v["eye"][2]), up(v["up"][0], v["up"][1], v["up"][2]);
      CHECK(eye.norm() == doctest::Approx(2.5).epsilon(1e-9));
      CHECK(eye.dot(u) == doctest::Approx(2.5 * 0.5).epsilon(1e-9));  // sin 30 degrees above the plane
      CHECK(up.dot(u) > 0.8);                                          // the axis points up in the image
    }
    CHECK(j["cameras"] == "orbit about " + std::string(axis[0] == '-' ? "" : "+") + axis);
  }
  // --up z is the library's orbit: the same images as without --up.
  REQUIRE(run_cli("-q render " + kModel + " --orbit 5 --size 4x4 -o " + s / "plain" + kCheap).status == 0);
  CHECK(read_bytes(s / "plain/view_003.png") == read_bytes(s / "oz/view_003.png"));
  CHECK(read_bytes(s / "plain/view_003.png") != read_bytes(s / "oy/view_003.png"));
}

TEST_CASE("a view reports progress within it on a terminal, and renders the pixels of the same rays in a ray file") {
  const Scratch s("render_blocks");
  // 128 x 128 = 16384 rays in chunks of 256: the library reports each chunk done.
  const std::string cmd = std::string(MNEU_CLI) + " --threads 2 render " + kModel +
                          " --orbit 1 --size 128x128 --exr -o " + s / "v" + kCheap;
  // On a terminal (script(1) gives the command one), the line updates within the view.
  FILE* p = popen(("script -qec \"" + cmd + "\" /dev/null 2>&1").c_str(), "r");
  REQUIRE(p);
  std::string out;
  char buf[4096];
  for (std::size_t n; (n = fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, n);
  CHECK(pclose(p) == 0);
  INFO(out);
  CHECK(std::regex_search(out, std::regex("view 1/1 [0-9]+/16384 rays")));
  // The same rays in one call (render --rays): the depth of every pixel is bit-identical.
  const Camera cam = orbit_cameras(1, 2.5, 30.0, 128, 128, 0.9)[0];
  const RayBatch rays = camera_rays(cam);
  write_npy(s / "rays.npy", Tensorf(rays));
  REQUIRE(run_cli("--threads 2 -q render " + kModel + " --rays " + s / "rays.npy" + " -o " + s / "one.npy" + kCheap).status == 0);
  const Tensorf one = read_npy(s / "one.npy").tensor_f32();
  const ImageF depth = read_exr(s / "v/view_000_depth.exr");
  REQUIRE(depth.data.size() == std::size_t(one.rows()));
  bool same = true;
  for (Eigen::Index i = 0; i < one.rows(); ++i) same = same && depth.data[std::size_t(i)] == one(i, 3);
  CHECK(same);
}

TEST_CASE("--json on import, train, extract and render reports what was written") {
  const Scratch s("render_json");
  const json imp = run_json("import " + kCkpt + " --scale 1.5 --json -o " + s / "m.safetensors");
  CHECK(imp["output"] == s / "m.safetensors");
  CHECK(imp["scale"] == 1.5);
  CHECK(imp["scale_assumed"] == false);
  CHECK(imp["scale_mat_assumed"] == true);
  CHECK(imp["tensors"] == 15 + 9 + 1 + 16);
  const json tr = run_json("train builtin --iters 2 --batch-rays 8 --samples 4 --importance 4 --up-steps 2 --scene-views 2 "
                           "--scene-size 8 --json -o " + s / "t.safetensors");
  CHECK(tr["iteration"] == 2);
  CHECK(tr["images"] == 2);
  CHECK(fs::exists(tr["optimizer_state"].get<std::string>()));
  const json ex = run_json("extract " + kModel + " --res 24 --json -o " + s / "m.ply");
  CHECK(ex["vertices"].get<long>() > 100);
  CHECK(ex["watertight"].is_boolean());
  CHECK(ex["extraction"]["grid"] == 24);
  CHECK(ex["extraction"]["nodes"] == 24 * 24 * 24);
  CHECK(ex["extraction"]["evaluations"].get<long>() > 0);
  const json re = run_json("render " + kModel + " --orbit 2 --size 4x3 --json -o " + s / "v" + kCheap);
  REQUIRE(re["views"].size() == 2);
  CHECK(re["views"][1]["width"] == 4);
  CHECK(fs::exists(re["views"][1]["file"].get<std::string>()));
  write_npy(s / "rays.npy", Tensorf(Tensorf::Ones(3, 6)));
  const json rr = run_json("render " + kModel + " --rays " + s / "rays.npy" + " --json -o " + s / "r.npy" + kCheap);
  CHECK(rr["rays"] == 3);
  CHECK(fs::exists(s / "r.npy"));
}

}  // namespace test_cli_render
