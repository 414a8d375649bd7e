// field/dataset_neus.cpp: the NeuS / IDR dataset format (NEUS.md "Dataset").
#include <algorithm>
#include <filesystem>

#include <Eigen/LU>
#include <Eigen/QR>

#include <mneu/core/error.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/dataset.hpp>

namespace mneu {

namespace fs = std::filesystem;

void decompose_projection(const Eigen::Matrix<double, 3, 4>& P, Eigen::Matrix3d& K, Eigen::Matrix4d& c2w,
                          const std::string& what) {
  if (!P.allFinite()) throw Error(what, "", "projection matrix has NaN or Inf");
  const Eigen::Matrix3d M = P.leftCols<3>();
  if (!(std::abs(M.determinant()) > 1e-12 * std::pow(M.norm(), 3)))
    throw Error(what, "", "projection matrix is singular (its left 3 x 3 block has no inverse)");
  // RQ decomposition M = K R (K upper triangular, R orthonormal) from the QR decomposition of the
  // row-and-column-reversed transpose, as decomposeProjectionMatrix computes it.
  Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
  J(0, 2) = J(1, 1) = J(2, 0) = 1;
  const Eigen::HouseholderQR<Eigen::Matrix3d> qr((J * M).transpose());
  const Eigen::Matrix3d Q = qr.householderQ();
  const Eigen::Matrix3d Rq = qr.matrixQR().triangularView<Eigen::Upper>();
  K = J * Rq.transpose() * J;
  Eigen::Matrix3d R = J * Q.transpose();
  // Positive diagonal of K; a projection given up to a negative scale gives det(R) = -1: negate R.
  const Eigen::Matrix3d D = K.diagonal().array().sign().matrix().asDiagonal();
  K = K * D;
  R = D * R;
  if (R.determinant() < 0) R = -R;
  K /= K(2, 2);
  // Camera centre: the null vector of P.
  const Eigen::Vector3d C = -M.inverse() * P.col(3);
  c2w.setIdentity();
  c2w.topLeftCorner<3, 3>() = R.transpose();
  c2w.block<3, 1>(0, 3) = C;
}

namespace {

std::vector<fs::path> pngs(const fs::path& dir) {
  std::vector<fs::path> v;
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return v;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    std::string ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
    if (e.is_regular_file() && ext == ".png") v.push_back(e.path());
  }
  std::sort(v.begin(), v.end());
  return v;
}

Eigen::Matrix4d mat4(const std::map<std::string, NpyArray>& npz, const std::string& key, const std::string& file) {
  auto it = npz.find(key);
  if (it == npz.end()) throw Error(file, "entry '" + key + "'", "missing");
  if (it->second.shape != std::vector<std::int64_t>{4, 4}) throw Error(file, "entry '" + key + "'", "expected a 4 x 4 matrix");
  const auto v = it->second.values_f64();
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[std::size_t(r * 4 + c)];
  return m;
}

}  // namespace

Dataset read_neus_dataset(const std::string& dir) {
  const fs::path root(dir), cams = root / "cameras_sphere.npz";
  const auto npz = read_npz(cams.string());
  const auto images = pngs(root / "image"), masks = pngs(root / "mask");
  if (images.empty()) throw Error((root / "image").string(), "", "no PNG images");
  // Image i pairs with world_mat_i by sorted name, so a missing or extra image would shift every pair
  // after it: the counts must agree.
  std::size_t n_cams = 0;
  while (npz.count("world_mat_" + std::to_string(n_cams))) ++n_cams;
  if (n_cams != images.size())
    throw Error((root / "image").string(), "",
                std::to_string(images.size()) + " PNG images for " + std::to_string(n_cams) + " cameras (world_mat_0.." +
                    std::to_string(n_cams == 0 ? 0 : n_cams - 1) + " in " + cams.string() +
                    "): one image per camera, paired in sorted name order");
  if (!masks.empty() && masks.size() != images.size())
    throw Error((root / "mask").string(), "", std::to_string(masks.size()) + " masks for " + std::to_string(images.size()) + " images");
  Dataset ds;
  ds.kind = "neus";
  for (std::size_t i = 0; i < images.size(); ++i) {
    const std::string wk = "world_mat_" + std::to_string(i), sk = "scale_mat_" + std::to_string(i);
    const Eigen::Matrix4d W = mat4(npz, wk, cams.string()), S = mat4(npz, sk, cams.string());
    if (i == 0) ds.scale_mat = S;
    const Eigen::Matrix<double, 3, 4> P = (W * S).topRows<3>();
    Eigen::Matrix3d K;
    Camera c;
    decompose_projection(P, K, c.c2w, cams.string() + " " + wk);
    Image8 im = read_png(images[i].string());
    c.width = im.width;
    c.height = im.height;
    c.fx = K(0, 0);
    c.fy = K(1, 1);
    c.cx = K(0, 2);
    c.cy = K(1, 2);
    ds.cameras.push_back(c);
    ds.names.push_back(images[i].string());
    if (!masks.empty()) {
      const Image8 mk = read_png(masks[i].string());
      if (mk.width != im.width || mk.height != im.height)
        throw Error(masks[i].string(), "", "mask size differs from its image");
      Image8 m1{mk.width, mk.height, 1, std::vector<std::uint8_t>(std::size_t(mk.width) * mk.height)};
      for (int y = 0; y < mk.height; ++y)
        for (int x = 0; x < mk.width; ++x) m1.at(x, y, 0) = mk.at(x, y, 0);
      ds.masks.push_back(std::move(m1));
    }
    ds.images.push_back(std::move(im));
  }
  return ds;
}

Dataset read_dataset(const std::string& dir, const std::string& split) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(dir, "", "no such dataset directory");
  if (fs::exists(fs::path(dir) / ("transforms_" + split + ".json"), ec)) return read_nerf_synthetic(dir, split);
  if (fs::exists(fs::path(dir) / "cameras_sphere.npz", ec)) return read_neus_dataset(dir);
  throw Error(dir, "", "not a dataset: expected transforms_" + split + ".json (NeRF-synthetic) or cameras_sphere.npz (NeuS/IDR)");
}

}  // namespace mneu
