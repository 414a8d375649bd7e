// tests/tools/test_cli_model.cpp: mneu import, info, render and query on the fixture checkpoint.
// Reference values: tests/data/neus/render_expected.npz and expected.npz (PyTorch). Error norm as in
// tests/field/test_render.cpp: max |mneu - ref| / max |ref| per output.
#include <doctest/doctest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>

#include <nlohmann/json.hpp>
#include <unistd.h>

#include "cli_util.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>

namespace test_cli_model {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

const std::string kData = std::string(MNEU_TEST_DATA) + "/neus/";
const std::string kCkpt = kData + "ckpt_001000.pth";

std::string q(const std::string& s) { return "'" + s + "'"; }

double rel_err_cols(const Tensorf& out, int c0, int nc, const std::vector<double>& ref) {
  REQUIRE(std::size_t(out.rows()) * std::size_t(nc) == ref.size());
  double num = 0, den = 0;
  for (Eigen::Index r = 0; r < out.rows(); ++r)
    for (int c = 0; c < nc; ++c) {
      const double b = ref[std::size_t(r) * std::size_t(nc) + std::size_t(c)];
      num = std::max(num, std::abs(double(out(r, c0 + c)) - b));
      den = std::max(den, std::abs(b));
    }
  return den > 0 ? num / den : num;
}

std::string import_fixture(const Scratch& s) {
  const std::string model = s / "model.safetensors";
  const CliResult r = run_cli("import " + q(kCkpt) + " -o " + q(model) + " --scale 1.5");
  INFO(r.out);
  REQUIRE(r.status == 0);
  REQUIRE(fs::exists(model));
  return model;
}

}  // namespace

TEST_CASE("mneu import converts the fixture checkpoint and mneu info describes it") {
  const Scratch s("import");
  const std::string model = import_fixture(s);
  const CliResult r = run_cli("info " + q(model));
  INFO(r.out);
  CHECK(r.status == 0);
  CHECK(r.out.find("mneu model file") != std::string::npos);
  CHECK(r.out.find("5 linear layers (4 hidden x 48)") != std::string::npos);
  CHECK(r.out.find("skip at [2]") != std::string::npos);
  CHECK(r.out.find("scale 1.5") != std::string::npos);
  CHECK(r.out.find("channel order bgr") != std::string::npos);
  CHECK(r.out.find("background NeRF: on, 4 x 32") != std::string::npos);
  CHECK(r.out.find("total") != std::string::npos);
  CHECK(r.out.find("configuration: {") != std::string::npos);

  // --json: machine-readable, with counts that add up; the .pth itself gives the same answer.
  const CliResult j = run_cli("info " + q(model) + " --json");
  REQUIRE(j.status == 0);
  const nlohmann::json info = nlohmann::json::parse(j.out);
  CHECK(info["kind"] == "mneu_model");
  CHECK(info["architecture"]["sdf"]["width"] == 48);
  CHECK(info["architecture"]["sdf"]["d_feature"] == 16);
  CHECK(info["architecture"]["color"]["color_order"] == "bgr");
  CHECK(info["architecture"]["background"]["enabled"] == true);
  CHECK(info["config"]["sdf"]["d_hidden"] == 48);
  std::size_t sum = 0;
  for (const char* g : {"sdf", "color", "variance", "nerf"}) sum += info["parameters"][g]["floats"].get<std::size_t>();
  CHECK(info["parameters"]["total"]["floats"].get<std::size_t>() == sum);
  CHECK(info["parameters"]["variance"]["floats"] == 1);
  CHECK(info["parameters"]["total"]["tensors"] == 15 + 9 + 1 + 16);
  const CliResult jp = run_cli("info " + q(kCkpt) + " --scale 1.5 --json");
  REQUIRE(jp.status == 0);
  const nlohmann::json infop = nlohmann::json::parse(jp.out);
  CHECK(infop["kind"] == "neus_checkpoint");
  CHECK(infop["parameters"] == info["parameters"]);
  CHECK(infop["config"] == info["config"]);
}

TEST_CASE("mneu import --scale-mat takes scale_mat_0 from cameras_sphere.npz") {
  const Scratch s("scalemat");
  double sm[16] = {2, 0, 0, 0.5, 0, 2, 0, -1, 0, 0, 2, 3, 0, 0, 0, 1};
  write_npz(s / "cameras_sphere.npz", {{"scale_mat_0", npy_array(sm, {4, 4})}, {"world_mat_0", npy_array(sm, {4, 4})}});
  const CliResult r = run_cli("import " + q(kCkpt) + " -o " + q(s / "m.safetensors") + " --scale-mat " +
                              q(s / "cameras_sphere.npz"));
  INFO(r.out);
  REQUIRE(r.status == 0);
  const nlohmann::json info = nlohmann::json::parse(run_cli("info --json " + q(s / "m.safetensors")).out);
  CHECK(info["config"]["scale_mat"][0][0] == 2.0);
  CHECK(info["config"]["scale_mat"][2][3] == 3.0);
  // A file without scale_mat_0.
  write_npz(s / "other.npz", {{"world_mat_0", npy_array(sm, {4, 4})}});
  const CliResult bad = run_cli("import " + q(kCkpt) + " -o " + q(s / "m2.safetensors") + " --scale-mat " + q(s / "other.npz"));
  CHECK(bad.status == 1);
  CHECK(bad.out.find("other.npz") != std::string::npos);
  CHECK(bad.out.find("scale_mat_0") != std::string::npos);
  CHECK_FALSE(fs::exists(s / "m2.safetensors"));
}

TEST_CASE("mneu render --rays matches PyTorch's renderer on the fixture rays") {
  const Scratch s("rays");
  const std::string model = import_fixture(s);
  const auto ref = read_npz(kData + "render_expected.npz");
  const Tensorf rays = ref.at("rays").tensor_f32();
  write_npy(s / "rays.npy", rays);
  write_npy(s / "rays64.npy", Tensor<double>(rays.cast<double>()));
  struct Run {
    std::string args, key;
  };
  for (const Run& run : {Run{"", "black"}, Run{" --outside 0 --white", "white"}, Run{" --outside 0", "inner"}}) {
    CAPTURE(run.key);
    for (const char* file : {"rays.npy", "rays64.npy"}) {
      const std::string out = s / ("out_" + run.key + ".npy");
      // --sampler exact: NeuS's sampler, as PyTorch ran it (the fast one drops up to 1e-3 of weight).
      const CliResult r = run_cli("render " + q(model) + " --rays " + q(s / file) + " -o " + q(out) + run.args +
                                  " --sampler exact --force");
      INFO(r.out);
      REQUIRE(r.status == 0);
      const NpyArray a = read_npy(out);
      CHECK(a.dtype == "f4");
      REQUIRE(a.shape == std::vector<std::int64_t>{rays.rows(), 8});
      const Tensorf o = a.tensor_f32();
      const double e_rgb = rel_err_cols(o, 0, 3, ref.at("f64_" + run.key + "_rgb").values_f64());
      const double e_d = rel_err_cols(o, 3, 1, ref.at("f64_" + run.key + "_depth").values_f64());
      const double e_w = rel_err_cols(o, 4, 1, ref.at("f64_" + run.key + "_weight_sum").values_f64());
      const double e_n = rel_err_cols(o, 5, 3, ref.at("f64_" + run.key + "_normal").values_f64());
      MESSAGE(run.key << " (" << std::string(file) << "): rgb " << e_rgb << ", depth " << e_d << ", weight sum " << e_w << ", normal " << e_n);
      CHECK(e_rgb <= 1e-4);
      CHECK(e_d <= 1e-4);
      CHECK(e_w <= 1e-4);
      CHECK(e_n <= 1e-4);
    }
  }
  // The official checkpoint renders the same without an import.
  const CliResult r = run_cli("render " + q(kCkpt) + " --scale 1.5 --rays " + q(s / "rays.npy") + " -o " + q(s / "pth.npy") +
                              " --sampler exact");
  REQUIRE(r.status == 0);
  CHECK(read_file(s / "pth.npy") == read_file(s / "out_black.npy"));
}

TEST_CASE("mneu query returns sdf, gradient and feature per point") {
  const Scratch s("query");
  const std::string model = import_fixture(s);
  const auto ex = read_npz(kData + "expected.npz");
  write_npy(s / "pts.npy", ex.at("points").tensor_f32());
  const CliResult r = run_cli("query " + q(model) + " --points " + q(s / "pts.npy") + " -o " + q(s / "q.npy"));
  INFO(r.out);
  REQUIRE(r.status == 0);
  const NpyArray a = read_npy(s / "q.npy");
  REQUIRE(a.shape == std::vector<std::int64_t>{64, 1 + 3 + 16});
  const Tensorf o = a.tensor_f32();
  CHECK(rel_err_cols(o, 0, 1, ex.at("f64_sdf").values_f64()) <= 1e-5);
  CHECK(rel_err_cols(o, 1, 3, ex.at("f64_gradient").values_f64()) <= 1e-5);
  CHECK(rel_err_cols(o, 4, 16, ex.at("f64_feature").values_f64()) <= 1e-5);
}

TEST_CASE("mneu render --orbit and --dataset write PNG images, and EXR depth and normal maps") {
  const Scratch s("views");
  const std::string model = import_fixture(s);
  const std::string views = s / "views";
  CliResult r = run_cli("render " + q(model) + " --orbit 2 --size 16x12 --exr -o " + q(views));
  INFO(r.out);
  REQUIRE(r.status == 0);
  CHECK(r.out.find("view 2/2") != std::string::npos);
  for (const char* f : {"view_000.png", "view_001.png", "view_000_depth.exr", "view_001_normal.exr"})
    CHECK(fs::exists(fs::path(views) / f));
  const Image8 img = read_png(views + "/view_000.png");
  CHECK(img.width == 16);
  CHECK(img.height == 12);
  CHECK(img.channels == 3);
  const ImageF depth = read_exr(views + "/view_000_depth.exr"), normal = read_exr(views + "/view_001_normal.exr");
  CHECK(depth.channels == 1);
  CHECK(normal.channels == 3);
  CHECK(depth.width == 16);
  // Again: the images exist, so nothing is written without --force; --quiet prints no progress.
  const std::string before = read_file(views + "/view_000.png");
  r = run_cli("render " + q(model) + " --orbit 2 --size 16x12 -o " + q(views));
  CHECK(r.status == 1);
  CHECK(r.out.find("view_000.png") != std::string::npos);
  r = run_cli("render " + q(model) + " --orbit 2 --size 16x12 --white -o " + q(views) + " --force --quiet");
  CHECK(r.status == 0);
  CHECK(r.out.find("view 1/2") == std::string::npos);
  CHECK(read_file(views + "/view_000.png") != before);  // white background now

  // A NeRF-synthetic dataset's cameras (two views of 8 x 6), rendered at their own size and resized.
  Dataset ds;
  ds.cameras = orbit_cameras(2, 2.5, 20, 8, 6, 0.9);
  for (int i = 0; i < 2; ++i) {
    Image8 im;
    im.width = 8, im.height = 6, im.channels = 3;
    im.data.assign(8 * 6 * 3, 128);
    ds.images.push_back(im);
  }
  write_nerf_synthetic(s / "ds", ds, "test");
  r = run_cli("render " + q(model) + " --dataset " + q(s / "ds") + " -o " + q(s / "dsviews"));
  REQUIRE(r.status == 0);
  CHECK(read_png(s / "dsviews/view_001.png").width == 8);
  r = run_cli("render " + q(model) + " --dataset " + q(s / "ds") + " --size 4x3 -o " + q(s / "dsviews") + " --force");
  REQUIRE(r.status == 0);
  CHECK(read_png(s / "dsviews/view_001.png").height == 3);
  r = run_cli("render " + q(model) + " --dataset " + q(s / "ds") + " --split train -o " + q(s / "x"));
  CHECK(r.status == 1);
  CHECK(r.out.find("transforms_train.json") != std::string::npos);
}

TEST_CASE("model commands: bad input exits 1 naming the file, bad usage exits 2, outputs are protected") {
  const Scratch s("errors");
  const std::string model = import_fixture(s);
  write_npy(s / "rays.npy", read_npz(kData + "render_expected.npz").at("rays").tensor_f32());

  SUBCASE("a missing model file") {
    const CliResult r = run_cli("info " + q(s / "no_such_model.safetensors"));
    CHECK(r.status == 1);
    CHECK(r.out.find("no_such_model.safetensors") != std::string::npos);
    const CliResult r2 = run_cli("render " + q(s / "nope.pth") + " --rays " + q(s / "rays.npy") + " -o " + q(s / "o.npy"));
    CHECK(r2.status == 1);
    CHECK(r2.out.find("nope.pth") != std::string::npos);
    const CliResult r3 = run_cli("query " + q(model) + " --points " + q(s / "missing_pts.npy") + " -o " + q(s / "o.npy"));
    CHECK(r3.status == 1);
    CHECK(r3.out.find("missing_pts.npy") != std::string::npos);
  }
  SUBCASE("a truncated .pth") {
    const std::string bytes = read_file(kCkpt);
    write_file_atomic(s / "truncated.pth", bytes.substr(0, bytes.size() / 2));
    for (const std::string& cmd : {"info " + q(s / "truncated.pth"),
                                   "import " + q(s / "truncated.pth") + " -o " + q(s / "t.safetensors")}) {
      const CliResult r = run_cli(cmd);
      INFO(r.out);
      CHECK(r.status == 1);
      CHECK(r.out.find("truncated.pth") != std::string::npos);
      CHECK(std::count(r.out.begin(), r.out.end(), '\n') == 1);  // one message
    }
    CHECK_FALSE(fs::exists(s / "t.safetensors"));
  }
  SUBCASE("rays with 5 columns, NaN rays, points with 2 columns") {
    write_npy(s / "rays5.npy", Tensorf(Tensorf::Ones(4, 5)));
    CliResult r = run_cli("render " + q(model) + " --rays " + q(s / "rays5.npy") + " -o " + q(s / "o.npy"));
    CHECK(r.status == 1);
    CHECK(r.out.find("rays5.npy") != std::string::npos);
    CHECK(r.out.find("N x 6") != std::string::npos);
    Tensorf nan = Tensorf::Ones(3, 6);
    nan(1, 2) = std::numeric_limits<float>::quiet_NaN();
    write_npy(s / "nan.npy", nan);
    r = run_cli("render " + q(model) + " --rays " + q(s / "nan.npy") + " -o " + q(s / "o.npy"));
    CHECK(r.status == 1);
    CHECK(r.out.find("row 1") != std::string::npos);
    write_npy(s / "pts2.npy", Tensorf(Tensorf::Ones(4, 2)));
    r = run_cli("query " + q(model) + " --points " + q(s / "pts2.npy") + " -o " + q(s / "o.npy"));
    CHECK(r.status == 1);
    CHECK(r.out.find("N x 3") != std::string::npos);
    CHECK_FALSE(fs::exists(s / "o.npy"));
  }
  SUBCASE("bad usage") {
    CHECK(run_cli("render " + q(model) + " --rays " + q(s / "rays.npy") + " -o " + q(s / "o.npy") + " --no-such-option").status == 2);
    CHECK(run_cli("info " + q(model) + " --bogus").status == 2);
    CHECK(run_cli("import " + q(kCkpt)).status == 2);                         // no -o
    CHECK(run_cli("render " + q(model) + " -o " + q(s / "o.npy")).status == 2);  // no mode
    CHECK(run_cli("render " + q(model) + " --orbit 2 --rays " + q(s / "rays.npy") + " -o " + q(s / "o")).status == 2);
    CHECK(run_cli("render " + q(model) + " --orbit 2 --size 10by5 -o " + q(s / "o")).status == 2);
    CHECK(run_cli("render " + q(model) + " --rays " + q(s / "rays.npy") + " --importance 6 -o " + q(s / "o.npy")).status == 2);
  }
  SUBCASE("an existing output is kept without --force; an input is never overwritten") {
    const std::string out = s / "out.npy";
    write_file_atomic(out, "precious");
    CliResult r = run_cli("render " + q(model) + " --rays " + q(s / "rays.npy") + " -o " + q(out));
    CHECK(r.status == 1);
    CHECK(r.out.find("out.npy") != std::string::npos);
    CHECK(r.out.find("--force") != std::string::npos);
    CHECK(read_file(out) == "precious");
    r = run_cli("render " + q(model) + " --rays " + q(s / "rays.npy") + " -o " + q(out) + " --force");
    CHECK(r.status == 0);
    CHECK(read_npy(out).shape[1] == 8);
    const std::string model_bytes = read_file(model);
    r = run_cli("import " + q(kCkpt) + " -o " + q(model));
    CHECK(r.status == 1);
    r = run_cli("render " + q(model) + " --rays " + q(s / "rays.npy") + " -o " + q(s / "rays.npy") + " --force");
    CHECK(r.status == 1);
    CHECK(r.out.find("input") != std::string::npos);
    r = run_cli("query " + q(model) + " --points " + q(s / "rays.npy") + " -o " + q(model) + " --force");
    CHECK(r.status == 1);
    CHECK(read_file(model) == model_bytes);
    r = run_cli("import " + q(model) + " -o " + q(s / "again.safetensors"));  // already an mneu file
    CHECK(r.status == 1);
  }
}

TEST_CASE("render, query, import and info --help list their options and defaults") {
  CliResult r = run_cli("render --help");
  CHECK(r.status == 0);
  for (const char* opt : {"--rays", "--orbit", "--dataset", "--size", "--exr", "--white", "--samples", "--importance",
                          "--outside", "--radius", "--fov", "--force", "--scale"})
    CHECK(r.out.find(opt) != std::string::npos);
  CHECK(r.out.find("64") != std::string::npos);
  CHECK(r.out.find("2.5") != std::string::npos);
  for (const char* cmd : {"query --help", "import --help", "info --help"}) {
    r = run_cli(cmd);
    CHECK(r.status == 0);
    CHECK(r.out.find("--") != std::string::npos);
  }
  CHECK(run_cli("import --help").out.find("--scale-mat") != std::string::npos);
  CHECK(run_cli("info --help").out.find("--json") != std::string::npos);
}

TEST_CASE("bench edit --save-model writes the fitted reference model, with --skip-edits too; it needs --model reference") {
  const Scratch s("benchfit");
  // Two SDF and one colour iteration: the file and its inv_s are the point, not the fit.
  CliResult r = run_cli("--threads 2 bench edit --model reference --fit-sdf-iters 2 --fit-color-iters 1 --fit-inv-s 150 "
                        "--save-model " + q(s / "young.safetensors") + " --skip-reference --skip-edits");
  INFO(r.out);
  REQUIRE(r.status == 0);
  CHECK(r.out.find("inv_s 150") != std::string::npos);
  r = run_cli("info " + q(s / "young.safetensors"));
  CHECK(r.status == 0);
  CHECK(r.out.find("inv_s = exp(10 variance) = 150") != std::string::npos);
  CHECK(r.out.find("background NeRF: off") != std::string::npos);
  r = run_cli("bench edit --save-model " + q(s / "x.safetensors") + " --skip-reference --skip-edits");
  CHECK(r.status == 2);
  CHECK(r.out.find("--save-model saves the fitted model of --model reference; --model is not given") != std::string::npos);
  CHECK_FALSE(std::filesystem::exists(s / "x.safetensors"));
}

}  // namespace test_cli_model
