#pragma once
// A NeuS/IDR case folder for the CLI tests: cameras_sphere.npz (world_mat_i, scale_mat_i), image/ and
// mask/, as NeuS's data loader reads it (field/dataset.hpp).
#include <Eigen/LU>
#include <cstdio>
#include <filesystem>
#include <map>

#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>

// `views` cameras on a sphere of radius 2.5 in NeuS space, `size` x `size` images of one grey and full
// masks; every scale_mat_i = S (NeuS space -> world). NeuS projects NeuS-space points by
// P = world_mat @ scale_mat, so world_mat = K [R|t]_neus S^-1.
inline void write_neus_case(const std::filesystem::path& dir, int views, int size,
                            const Eigen::Matrix4d& S = Eigen::Matrix4d::Identity(), std::uint8_t grey = 90) {
  namespace fs = std::filesystem;
  fs::remove_all(dir);
  fs::create_directories(dir / "image");
  fs::create_directories(dir / "mask");
  const auto cams = mneu::sphere_cameras(views, 2.5, size, size, 0.9);
  std::map<std::string, mneu::NpyArray> npz;
  for (std::size_t i = 0; i < cams.size(); ++i) {
    Eigen::Matrix4d K4 = Eigen::Matrix4d::Identity();
    K4.topLeftCorner<3, 3>() = cams[i].K();
    npz["world_mat_" + std::to_string(i)] = mneu::npy_array(mneu::Tensor<double>(K4 * cams[i].c2w.inverse() * S.inverse()));
    npz["scale_mat_" + std::to_string(i)] = mneu::npy_array(mneu::Tensor<double>(S));
    char name[32];
    std::snprintf(name, sizeof name, "%03zu.png", i);
    const std::size_t n = std::size_t(size) * std::size_t(size) * 3;
    mneu::write_png((dir / "image" / name).string(), mneu::Image8{size, size, 3, std::vector<std::uint8_t>(n, grey)});
    mneu::write_png((dir / "mask" / name).string(), mneu::Image8{size, size, 3, std::vector<std::uint8_t>(n, 255)});
  }
  mneu::write_npz((dir / "cameras_sphere.npz").string(), npz);
}
