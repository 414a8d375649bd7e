#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>

#include <Eigen/LU>

#include <mneu/core/error.hpp>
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

TEST_CASE("read_cameras: a NeuS folder's cameras and masks without decoding its images") {
  const auto dir = std::filesystem::temp_directory_path() / "mneu_test_neus_cameras";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir / "image");
  std::filesystem::create_directories(dir / "mask");
  const auto cams = sphere_cameras(2, 2.5, 40, 30, 0.9);
  std::map<std::string, NpyArray> npz;
  for (std::size_t i = 0; i < cams.size(); ++i) {
    Eigen::Matrix4d K4 = Eigen::Matrix4d::Identity();
    K4.topLeftCorner<3, 3>() = cams[i].K();
    npz["world_mat_" + std::to_string(i)] = mat(K4 * cams[i].c2w.inverse());
    npz["scale_mat_" + std::to_string(i)] = mat(Eigen::Matrix4d::Identity());
    write_png((dir / "image" / ("00" + std::to_string(i) + ".png")).string(),
              Image8{40, 30, 3, std::vector<std::uint8_t>(40 * 30 * 3, 90)});
    Image8 mk{40, 30, 1, std::vector<std::uint8_t>(40 * 30, 0)};
    for (int y = 0; y < 30; ++y)
      for (int x = 0; x < 20; ++x) mk.at(x, y, 0) = 255;  // the left half holds the object
    write_png((dir / "mask" / ("00" + std::to_string(i) + ".png")).string(), mk);
  }
  write_npz((dir / "cameras_sphere.npz").string(), npz);
  const Dataset ds = read_dataset(dir.string());
  const CameraSet cs = read_cameras(dir.string());
  REQUIRE(cs.cameras.size() == 2);
  CHECK(cs.kind == "neus");
  CHECK(cs.dir == dir.string());
  REQUIRE(cs.masks.size() == 2);
  for (std::size_t i = 0; i < 2; ++i) {
    CHECK(cs.cameras[i].c2w == ds.cameras[i].c2w);
    CHECK(cs.cameras[i].width == 40);
    CHECK(cs.cameras[i].height == 30);
    CHECK(cs.cameras[i].fx == ds.cameras[i].fx);
    CHECK(cs.masks[i].data == ds.masks[i].data);
  }
  // The mask test at the nearest pixel; outside the image is outside the mask.
  CHECK(cs.in_mask(0, {3.0, 5.0}));
  CHECK(cs.in_mask(0, {19.4, 29.4}));
  CHECK_FALSE(cs.in_mask(0, {19.6, 5.0}));
  CHECK_FALSE(cs.in_mask(0, {-0.6, 5.0}));
  CHECK_FALSE(cs.in_mask(0, {3.0, 29.6}));
  // A camera added without a mask sees its whole image.
  CameraSet aug = cs;
  aug.add(cams[0]);
  CHECK(aug.masks.size() == 3);
  CHECK_FALSE(aug.has_mask(2));
  CHECK(aug.in_mask(2, {30.0, 5.0}));
  CHECK_FALSE(aug.in_mask(2, {40.0, 5.0}));
  // Images are not decoded: a PNG whose header is intact and whose data is not still gives its size
  // (read_dataset, which decodes it, refuses it); a file that is no PNG is an Error naming it.
  const std::string bad = (dir / "image" / "001.png").string();
  {
    std::ofstream f(bad, std::ios::binary | std::ios::trunc);
    const unsigned char head[24] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 0, 0, 13, 'I', 'H', 'D', 'R',
                                    0, 0, 0, 40, 0, 0, 0, 30};
    f.write(reinterpret_cast<const char*>(head), 24);
    f << "not image data";
  }
  CHECK(read_cameras(dir.string()).cameras[1].height == 30);
  CHECK_THROWS_AS(read_dataset(dir.string()), Error);
  { std::ofstream f(bad, std::ios::binary | std::ios::trunc); f << "GIF89a"; }
  CHECK_THROWS_WITH_AS(read_cameras(dir.string()), doctest::Contains("001.png"), Error);
  std::filesystem::remove_all(dir);
}

TEST_CASE("read_cameras: a NeRF-synthetic folder's cameras, its alpha as masks") {
  const auto dir = std::filesystem::temp_directory_path() / "mneu_test_nerf_cameras";
  std::filesystem::remove_all(dir);
  Dataset ds;
  ds.cameras = sphere_cameras(2, 2.5, 24, 24, 0.9);
  for (int i = 0; i < 2; ++i) {
    ds.images.push_back(Image8{24, 24, 3, std::vector<std::uint8_t>(24 * 24 * 3, 100)});
    Image8 mk{24, 24, 1, std::vector<std::uint8_t>(24 * 24, 0)};
    mk.at(5, 7, 0) = 255;
    ds.masks.push_back(mk);
  }
  write_nerf_synthetic(dir.string(), ds);
  const CameraSet cs = read_cameras(dir.string());
  CHECK(cs.kind == "nerf_synthetic");
  REQUIRE(cs.cameras.size() == 2);
  REQUIRE(cs.masks.size() == 2);
  CHECK((cs.cameras[1].c2w - ds.cameras[1].c2w).norm() < 1e-9);
  CHECK(cs.in_mask(1, {5.2, 6.9}));
  CHECK_FALSE(cs.in_mask(1, {6.0, 7.0}));
  std::filesystem::remove_all(dir);
}

}  // namespace test_dataset_neus
