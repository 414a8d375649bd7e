// CLI checks of broken datasets (issues 3 and 7): `mneu train DIR` and `mneu render --dataset DIR` on a
// NeuS/IDR folder with a missing image, a singular camera, a mask of the wrong size, and a NeRF-synthetic
// folder whose frame names a missing file: exit status 1, one message naming the file and the place, and
// no output written.
#include <doctest/doctest.h>

#include <Eigen/LU>
#include <filesystem>
#include <map>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include "neus_case.hpp"
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/atomic_file.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>

namespace test_cli_dataset {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {
fs::path tmpdir() { return test_fixtures::suite_dir("cli_dataset"); }

// A valid NeuS/IDR folder of 3 views, 16 x 16 (cameras_sphere.npz, image/, mask/).
void write_neus(const fs::path& dir) { write_neus_case(dir, 3, 16); }

std::string model_file() {
  const std::string m = (tmpdir() / "m.safetensors").string();
  if (!fs::exists(m)) save_model(NeusModel(ModelConfig::small(), 1), m);
  return m;
}

// Both commands on `dir`: exit 1, the message names `needle`, nothing written.
void expect_rejected(const fs::path& dir, const std::string& needle) {
  const fs::path out = tmpdir() / "out.safetensors", views = tmpdir() / "views";
  fs::remove(out);
  fs::remove_all(views);
  const auto t = run_cli("train " + dir.string() + " -o " + out.string() + " --iters 2 -q");
  CAPTURE(t.out);
  CHECK(t.status == 1);
  CHECK(t.out.find(needle) != std::string::npos);
  CHECK(t.out.find("error") != std::string::npos);
  CHECK_FALSE(fs::exists(out));
  const auto r = run_cli("render " + model_file() + " --dataset " + dir.string() + " -o " + views.string() + " -q");
  CAPTURE(r.out);
  CHECK(r.status == 1);
  CHECK(r.out.find(needle) != std::string::npos);
  CHECK((!fs::exists(views) || fs::is_empty(views)));
}
}  // namespace

TEST_CASE("a valid NeuS/IDR folder trains (the baseline of the broken ones below)") {
  const fs::path d = tmpdir() / "ok";
  write_neus(d);
  const fs::path out = tmpdir() / "ok.safetensors";
  fs::remove(out);
  const auto t = run_cli("train " + d.string() + " -o " + out.string() + " --iters 2 --checkpoint-every 0 -q");
  CHECK_MESSAGE(t.status == 0, t.out);
  CHECK(fs::exists(out));
}

TEST_CASE("a NeuS/IDR folder with a missing image is rejected, naming the image") {
  const fs::path d = tmpdir() / "missing";
  write_neus(d);
  fs::remove(d / "image" / "001.png");
  // Two images for three cameras: the pairs after the gap would shift, so it is an error.
  expect_rejected(d, "2 PNG images for 3 cameras");
}

TEST_CASE("a NeuS/IDR folder with a singular camera matrix is rejected, naming the camera") {
  const fs::path d = tmpdir() / "singular";
  write_neus(d);
  auto npz = read_npz((d / "cameras_sphere.npz").string());
  Tensor<double> W = Tensor<double>::Identity(4, 4);
  W.row(2).setZero();  // rank 3: no projection decomposes from it
  npz["world_mat_1"] = npy_array(W);
  write_npz((d / "cameras_sphere.npz").string(), npz);
  expect_rejected(d, "world_mat_1");
}

TEST_CASE("a NeuS/IDR folder whose mask has the wrong size is rejected, naming the mask") {
  const fs::path d = tmpdir() / "masksize";
  write_neus(d);
  write_png((d / "mask" / "002.png").string(), Image8{8, 8, 3, std::vector<std::uint8_t>(8 * 8 * 3, 255)});
  expect_rejected(d, "002.png");
}

TEST_CASE("a NeRF-synthetic frame naming a missing image is rejected, naming the file") {
  const fs::path d = tmpdir() / "synthetic";
  fs::remove_all(d);
  fs::create_directories(d);
  write_file_atomic((d / "transforms_train.json").string(),
                    R"({"camera_angle_x": 0.69, "frames": [{"file_path": "./train/r_0", "transform_matrix": )"
                    R"([[1,0,0,0],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}]})");
  fs::copy(d / "transforms_train.json", d / "transforms_test.json");
  expect_rejected(d, "r_0");
}

}  // namespace test_cli_dataset
