#include <doctest/doctest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <unistd.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/field/dataset.hpp>

namespace test_dataset {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& name)
      : path(fs::temp_directory_path() / ("mneu_test_dataset_" + name + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
  std::string str() const { return path.string(); }
};

Error catch_error(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e;
  }
  FAIL("expected mneu::Error");
  return Error("");
}

void check_same_cameras(const std::vector<Camera>& a, const std::vector<Camera>& b, double tol) {
  REQUIRE(a.size() == b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    CHECK(a[i].width == b[i].width);
    CHECK(a[i].height == b[i].height);
    CHECK(std::abs(a[i].fx - b[i].fx) < tol * a[i].fx);
    CHECK(std::abs(a[i].fy - b[i].fy) < tol * a[i].fy);
    CHECK(std::abs(a[i].cx - b[i].cx) < tol);
    CHECK(std::abs(a[i].cy - b[i].cy) < tol);
    CHECK((a[i].c2w - b[i].c2w).cwiseAbs().maxCoeff() < tol);
  }
}

void write_json(const fs::path& p, const json& j) { write_file_atomic(p.string(), j.dump(2)); }

json minimal_transforms(const std::vector<std::string>& files) {
  json frames = json::array();
  for (std::size_t i = 0; i < files.size(); ++i) {
    Eigen::Matrix4d gl = opencv_to_opengl(look_at({4.0 * std::sin(double(i)), -4.0 * std::cos(double(i)), 0.5}, {0, 0, 0}, {0, 0, 1}, 8, 8, 0.7).c2w);
    json m = json::array();
    for (int r = 0; r < 4; ++r) m.push_back({gl(r, 0), gl(r, 1), gl(r, 2), gl(r, 3)});
    frames.push_back({{"file_path", files[i]}, {"transform_matrix", m}});
  }
  return {{"camera_angle_x", 0.7}, {"frames", frames}};
}

Image8 solid(int w, int h, int channels, std::uint8_t v) {
  return {w, h, channels, std::vector<std::uint8_t>(std::size_t(w) * h * channels, v)};
}

}  // namespace

TEST_CASE("write_scene_dataset then read_nerf_synthetic round-trips cameras and images exactly") {
  TempDir dir("roundtrip");
  const ProceduralScene scene;
  write_scene_dataset(dir.str(), scene, 8, 4, 40, 30, 42);
  const Dataset expect = make_scene_dataset(scene, 8, 40, 30, 42);
  const Dataset train = read_nerf_synthetic(dir.str(), "train");
  CHECK(train.kind == "nerf_synthetic");
  CHECK((train.scale_mat - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff() == 0);
  check_same_cameras(train.cameras, expect.cameras, 1e-6);
  REQUIRE(train.images.size() == 8);
  REQUIRE(train.masks.size() == 8);
  for (std::size_t i = 0; i < 8; ++i) {
    CHECK(train.images[i].channels == 4);
    CHECK(train.images[i].data == expect.images[i].data);
    CHECK(train.masks[i].data == expect.masks[i].data);
  }
  // The read cameras render the very same images: the whole chain (OpenGL, normalization) is consistent.
  for (std::size_t i = 0; i < 8; ++i) CHECK(render_scene(scene, train.cameras[i], false).data == train.images[i].data);

  const Dataset test = read_nerf_synthetic(dir.str(), "test");
  REQUIRE(test.cameras.size() == 4);
  double min_gap = 1e9;
  for (const Camera& t : test.cameras) {
    CHECK(t.centre().z() == doctest::Approx(kNeusCameraDistance * 0.5));
    for (const Camera& c : train.cameras) min_gap = std::min(min_gap, (t.centre() - c.centre()).norm());
  }
  CHECK(min_gap > 0.1);
}

TEST_CASE("written transforms are NeRF-synthetic: OpenGL poses, camera_angle_x, paths without extension") {
  TempDir dir("format");
  const ProceduralScene scene;
  write_scene_dataset(dir.str(), scene, 3, 2, 20, 16, 1);
  const json j = json::parse(read_file((dir.path / "transforms_train.json").string()));
  CHECK(j["camera_angle_x"].get<double>() == doctest::Approx(0.9));
  REQUIRE(j["frames"].size() == 3);
  CHECK(j["frames"][0]["file_path"] == "./train/r_0");
  CHECK(fs::is_regular_file(dir.path / "train" / "r_0.png"));
  CHECK(fs::is_regular_file(dir.path / "test" / "r_1.png"));
  for (const json& f : j["frames"]) {
    Eigen::Matrix4d m;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) m(r, c) = f["transform_matrix"][std::size_t(r)][std::size_t(c)].get<double>();
    // An OpenGL camera looks down its -z (at the object at the origin) with +y up (+z world).
    const Eigen::Vector3d eye = m.block<3, 1>(0, 3);
    CHECK((-m.block<3, 1>(0, 2) + eye.normalized()).norm() < 1e-12);
    CHECK(m.block<3, 1>(0, 1).z() > 0);
  }
}

TEST_CASE("without mneu_scale_mat the normalization recovers a similarity world of the scene") {
  TempDir dir("normalize");
  const ProceduralScene scene;
  SceneDatasetOptions opt;
  opt.scale_mat = Eigen::Matrix4d::Identity();
  opt.scale_mat.block<3, 3>(0, 0) *= 3.0;  // world in other units, off the origin
  opt.scale_mat.block<3, 1>(0, 3) = Eigen::Vector3d(1, -2, 0.5);
  const Dataset ds = make_scene_dataset(scene, 6, 24, 18, 5, opt);
  write_nerf_synthetic(dir.str(), ds, "train");
  const fs::path jp = dir.path / "transforms_train.json";
  json j = json::parse(read_file(jp.string()));
  j.erase("mneu_scale_mat");
  write_json(jp, j);
  const Dataset back = read_nerf_synthetic(dir.str(), "train");
  CHECK((back.scale_mat - opt.scale_mat).cwiseAbs().maxCoeff() < 1e-9);
  check_same_cameras(back.cameras, ds.cameras, 1e-9);

  // NeRF-synthetic's own rig (cameras at 4.0311 looking at the origin) becomes a pure scale by 4.0311 / 2.5.
  std::vector<Eigen::Matrix4d> rig;
  for (const Camera& c : orbit_cameras(10, 4.0311, 35, 8, 8, 0.69)) rig.push_back(c.c2w);
  const Eigen::Matrix4d s = estimate_scale_mat(rig);
  CHECK(s(0, 0) == doctest::Approx(4.0311 / 2.5));
  CHECK(s.block<3, 1>(0, 3).norm() < 1e-9);
}

TEST_CASE("poses move between NeuS space and world and back, staying rigid") {
  Eigen::Matrix4d s = Eigen::Matrix4d::Identity();
  s.block<3, 3>(0, 0) = 2.0 * Eigen::Matrix3d(Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()));
  s.block<3, 1>(0, 3) = Eigen::Vector3d(0.5, 1, -1);
  const Camera c = look_at({1, 2, 0.5}, {0, 0, 0}, {0, 0, 1}, 8, 8, 0.7);
  const Eigen::Matrix4d w = pose_neus_to_world(s, c.c2w);
  CHECK((w.block<3, 1>(0, 3) - (s * c.c2w.col(3)).head<3>()).norm() < 1e-14);
  CHECK(w.block<3, 3>(0, 0).determinant() == doctest::Approx(1));
  CHECK((pose_world_to_neus(s, w) - c.c2w).cwiseAbs().maxCoeff() < 1e-14);
  Eigen::Matrix4d shear = Eigen::Matrix4d::Identity();
  shear(0, 1) = 0.5;
  CHECK_THROWS_AS(pose_neus_to_world(shear, c.c2w), Error);
}

TEST_CASE("a missing transforms file throws Error naming it") {
  TempDir dir("missing");
  const Error e = catch_error([&] { read_nerf_synthetic(dir.str(), "val"); });
  CHECK(e.file == (dir.path / "transforms_val.json").string());
}

TEST_CASE("malformed JSON throws Error naming the file and the byte offset") {
  TempDir dir("malformed");
  write_file_atomic((dir.path / "transforms_train.json").string(), "{\"camera_angle_x\": 0.7, \"frames\": [ }");
  const Error e = catch_error([&] { read_nerf_synthetic(dir.str()); });
  CHECK(e.file == (dir.path / "transforms_train.json").string());
  CHECK(e.where.rfind("byte ", 0) == 0);
  // Valid JSON missing a key names the key.
  write_json(dir.path / "transforms_train.json", json{{"frames", json::array()}});
  CHECK(catch_error([&] { read_nerf_synthetic(dir.str()); }).where == "camera_angle_x");
}

TEST_CASE("a missing image file throws Error naming the image and the frame") {
  TempDir dir("noimage");
  write_png((dir.path / "a.png").string(), solid(8, 8, 4, 100));
  write_json(dir.path / "transforms_train.json", minimal_transforms({"./a", "./train/nope"}));
  const Error e = catch_error([&] { read_nerf_synthetic(dir.str()); });
  CHECK(e.file == (dir.path / "train" / "nope.png").string());
  CHECK(e.where.find("frames[1]") != std::string::npos);
}

TEST_CASE("images of different sizes between frames throw Error naming the odd image") {
  TempDir dir("sizes");
  write_png((dir.path / "a.png").string(), solid(8, 8, 4, 100));
  write_png((dir.path / "b.png").string(), solid(8, 6, 4, 100));
  write_json(dir.path / "transforms_train.json", minimal_transforms({"a", "b.png"}));
  const Error e = catch_error([&] { read_nerf_synthetic(dir.str()); });
  CHECK(e.file == (dir.path / "b.png").string());
  CHECK(e.detail.find("differs") != std::string::npos);
  // Same sizes read fine; RGBA alpha becomes the mask.
  write_png((dir.path / "b.png").string(), solid(8, 8, 4, 7));
  const Dataset ds = read_nerf_synthetic(dir.str());
  REQUIRE(ds.masks.size() == 2);
  CHECK(ds.masks[1].data[0] == 7);
}

TEST_CASE("a frame with a singular transform matrix throws Error naming the frame") {
  TempDir dir("singular");
  write_png((dir.path / "a.png").string(), solid(8, 8, 3, 100));
  json j = minimal_transforms({"a", "a"});
  for (int r = 0; r < 3; ++r) j["frames"][1]["transform_matrix"][std::size_t(r)][0] = 0.0;
  write_json(dir.path / "transforms_train.json", j);
  const Error e = catch_error([&] { read_nerf_synthetic(dir.str()); });
  CHECK(e.file == (dir.path / "transforms_train.json").string());
  CHECK(e.where.find("frames[1]") != std::string::npos);
  CHECK(e.detail.find("singular") != std::string::npos);
  // A scaled (non-rigid) matrix is refused too.
  j = minimal_transforms({"a", "a"});
  for (int r = 0; r < 3; ++r) j["frames"][0]["transform_matrix"][std::size_t(r)][0] = 2.0 * j["frames"][0]["transform_matrix"][std::size_t(r)][0].get<double>();
  write_json(dir.path / "transforms_train.json", j);
  CHECK(catch_error([&] { read_nerf_synthetic(dir.str()); }).where.find("frames[0]") != std::string::npos);
}

TEST_CASE("write_nerf_synthetic refuses cameras the format cannot express") {
  TempDir dir("refuse");
  const ProceduralScene scene;
  Dataset ds = make_scene_dataset(scene, 2, 16, 12, 3);
  ds.cameras[1].cx += 1.5;  // off-centre principal point
  const Error e = catch_error([&] { write_nerf_synthetic(dir.str(), ds); });
  CHECK(e.where == "view 1");
  CHECK(!fs::exists(dir.path / "transforms_train.json"));
}

}  // namespace test_dataset
