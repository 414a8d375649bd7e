// field/dataset_neus.cpp: the NeuS / IDR dataset format (NEUS.md "Dataset").
#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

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

// Width and height from a PNG's IHDR chunk (the first 24 bytes), without decoding the image.
void png_size(const fs::path& path, int& width, int& height) {
  std::ifstream f(path, std::ios::binary);
  unsigned char b[24] = {};
  static const unsigned char sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (!f.read(reinterpret_cast<char*>(b), 24) || !std::equal(sig, sig + 8, b) || std::memcmp(b + 12, "IHDR", 4) != 0)
    throw Error(path.string(), "header", "not a PNG file (no PNG signature and IHDR chunk)");
  auto be32 = [&](int at) { return std::uint32_t(b[at]) << 24 | std::uint32_t(b[at + 1]) << 16 | std::uint32_t(b[at + 2]) << 8 | b[at + 3]; };
  const std::uint32_t w = be32(16), h = be32(20);
  if (w == 0 || h == 0 || w > (1u << 20) || h > (1u << 20))
    throw Error(path.string(), "IHDR", "image size " + std::to_string(w) + "x" + std::to_string(h) + " out of range");
  width = int(w);
  height = int(h);
}

// The NeuS/IDR folder; with_images false reads only the image sizes (CameraSet needs no pixels).
Dataset read_neus(const std::string& dir, bool with_images) {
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
    Image8 im;
    if (with_images) {
      im = read_png(images[i].string());
      c.width = im.width;
      c.height = im.height;
    } else {
      png_size(images[i], c.width, c.height);
    }
    c.fx = K(0, 0);
    c.fy = K(1, 1);
    c.cx = K(0, 2);
    c.cy = K(1, 2);
    ds.cameras.push_back(c);
    ds.names.push_back(images[i].string());
    if (!masks.empty()) {
      const Image8 mk = read_png(masks[i].string());
      if (mk.width != c.width || mk.height != c.height)
        throw Error(masks[i].string(), "", "mask size differs from its image");
      Image8 m1{mk.width, mk.height, 1, std::vector<std::uint8_t>(std::size_t(mk.width) * mk.height)};
      for (int y = 0; y < mk.height; ++y)
        for (int x = 0; x < mk.width; ++x) m1.at(x, y, 0) = mk.at(x, y, 0);
      ds.masks.push_back(std::move(m1));
    }
    if (with_images) ds.images.push_back(std::move(im));
  }
  return ds;
}

}  // namespace

Dataset read_neus_dataset(const std::string& dir) { return read_neus(dir, true); }

namespace {

enum class Layout { NerfSynthetic, Neus };

Layout dataset_layout(const std::string& dir, const std::string& split) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(dir, "", "no such dataset directory");
  if (fs::exists(fs::path(dir) / ("transforms_" + split + ".json"), ec)) return Layout::NerfSynthetic;
  if (fs::exists(fs::path(dir) / "cameras_sphere.npz", ec)) return Layout::Neus;
  throw Error(dir, "", "not a dataset: expected transforms_" + split + ".json (NeRF-synthetic) or cameras_sphere.npz (NeuS/IDR)");
}

}  // namespace

Dataset read_dataset(const std::string& dir, const std::string& split) {
  return dataset_layout(dir, split) == Layout::NerfSynthetic ? read_nerf_synthetic(dir, split) : read_neus_dataset(dir);
}

CameraSet camera_set(const Dataset& ds) {
  CameraSet cs;
  cs.cameras = ds.cameras;
  cs.masks = ds.masks;
  cs.scale_mat = ds.scale_mat;
  cs.kind = ds.kind;
  return cs;
}

CameraSet read_cameras(const std::string& dir, const std::string& split) {
  // NeRF-synthetic masks are the images' alpha: those are decoded (and dropped); NeuS/IDR images are not.
  CameraSet cs = camera_set(dataset_layout(dir, split) == Layout::NerfSynthetic ? read_nerf_synthetic(dir, split)
                                                                                : read_neus(dir, false));
  cs.dir = dir;
  return cs;
}

bool CameraSet::in_mask(std::size_t i, const Eigen::Vector2d& px) const {
  if (i >= cameras.size()) throw Error("camera set", "camera " + std::to_string(i), "out of range");
  const Camera& c = cameras[i];
  const double x = std::round(px.x()), y = std::round(px.y());
  if (!(x >= 0 && y >= 0 && x < c.width && y < c.height)) return false;
  if (!has_mask(i)) return true;
  const Image8& m = masks[i];
  if (m.width != c.width || m.height != c.height || m.channels < 1)
    throw Error("camera set", "mask " + std::to_string(i), "size differs from its camera's image");
  return m.at(int(x), int(y), 0) > 127;
}

void CameraSet::add(const Camera& c) {
  cameras.push_back(c);
  if (!masks.empty()) masks.push_back(Image8{});
}

}  // namespace mneu
