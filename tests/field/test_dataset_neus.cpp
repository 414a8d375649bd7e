#include <doctest/doctest.h>

#include <filesystem>

#include <Eigen/LU>

#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>

namespace test_dataset_neus {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {
NpyArray mat(const Eigen::Matrix4d& m) {
  Tensor<double> t = m;  // row-major
  return npy_array(t);
}
}  // namespace

TEST_CASE("a NeuS-format dataset's projection matrices decompose into the cameras that made them") {
  const auto dir = std::filesystem::temp_directory_path() / "mneu_test_neus_ds";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "image");
  std::filesystem::create_directories(dir / "mask");
  // Cameras in NeuS space, a scale_mat (world = S * neus), and world_mat = K [R|t]_world, as IDR writes.
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<3, 3>() *= 2.5;
  S.block<3, 1>(0, 3) << 0.3, -1.0, 4.0;
  const auto cams = sphere_cameras(3, 2.5, 40, 30, 0.9);
  std::map<std::string, NpyArray> npz;
  for (std::size_t i = 0; i < cams.size(); ++i) {
    Eigen::Matrix4d K4 = Eigen::Matrix4d::Identity();
    K4.topLeftCorner<3, 3>() = cams[i].K();
    const Eigen::Matrix4d world_w2c = (S * cams[i].c2w).inverse();  // a similarity: fine for P
    Eigen::Matrix4d W = K4 * world_w2c;
    W *= (i == 1 ? -3.0 : 7.0);  // P is defined up to scale, even a negative one
    npz["world_mat_" + std::to_string(i)] = mat(W);
    npz["scale_mat_" + std::to_string(i)] = mat(S);
    Image8 im{40, 30, 3, std::vector<std::uint8_t>(40 * 30 * 3, std::uint8_t(10 * i))};
    write_png((dir / "image" / ("00" + std::to_string(i) + ".png")).string(), im);
    Image8 mk{40, 30, 3, std::vector<std::uint8_t>(40 * 30 * 3, 255)};
    write_png((dir / "mask" / ("00" + std::to_string(i) + ".png")).string(), mk);
  }
  write_npz((dir / "cameras_sphere.npz").string(), npz);
  const Dataset ds = read_dataset(dir.string());
  REQUIRE(ds.cameras.size() == 3);
  CHECK(ds.kind == "neus");
  CHECK((ds.scale_mat - S).norm() < 1e-12);
  for (std::size_t i = 0; i < 3; ++i) {
    INFO("camera " << i);
    CHECK((ds.cameras[i].c2w - cams[i].c2w).norm() < 1e-9);
    CHECK(ds.cameras[i].fx == doctest::Approx(cams[i].fx));
    CHECK(ds.cameras[i].cy == doctest::Approx(cams[i].cy));
    CHECK(ds.images[i].at(3, 3, 0) == 10 * i);
    CHECK(ds.masks[i].channels == 1);
  }
  std::filesystem::remove_all(dir);
}

TEST_CASE("a singular projection matrix is an error naming the matrix") {
  Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
  P(0, 0) = 1;
  Eigen::Matrix3d K;
  Eigen::Matrix4d c2w;
  CHECK_THROWS_WITH(decompose_projection(P, K, c2w, "cams.npz world_mat_7"), doctest::Contains("world_mat_7"));
}

TEST_CASE("a folder that is no dataset says what it expected") {
  const auto dir = std::filesystem::temp_directory_path() / "mneu_test_not_ds";
  std::filesystem::create_directories(dir);
  CHECK_THROWS_WITH(read_dataset(dir.string()), doctest::Contains("cameras_sphere.npz"));
  std::filesystem::remove_all(dir);
}

}  // namespace test_dataset_neus
