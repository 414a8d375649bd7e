#include <mneu/field/dataset.hpp>

#include <Eigen/Dense>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <numbers>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/random.hpp>

namespace mneu {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// scale_mat = [s R0 | t; 0 0 0 1] with s > 0 and R0 a rotation; returns s and R0 or throws.
void split_similarity(const Eigen::Matrix4d& m, double* s, Eigen::Matrix3d* r0, const std::string& what) {
  const Eigen::Matrix3d a = m.block<3, 3>(0, 0);
  const double det = a.determinant();
  const bool bottom = (m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() < 1e-12;
  if (!(det > 0) || !bottom) throw Error(what, "", "scale_mat is not a similarity (det <= 0 or bad last row)");
  *s = std::cbrt(det);
  *r0 = a / *s;
  if (((*r0).transpose() * *r0 - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-9)
    throw Error(what, "", "scale_mat is not a similarity (its 3x3 part is not a uniform scale times a rotation)");
}

double uniform01(std::uint64_t* state) { return unit_double(splitmix64_next(*state)); }

json matrix_to_json(const Eigen::Matrix4d& m) {
  json rows = json::array();
  for (int r = 0; r < 4; ++r) rows.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return rows;
}

Eigen::Matrix4d matrix_from_json(const json& j, const std::string& file, const std::string& where) {
  if (!j.is_array() || j.size() != 4) throw Error(file, where, "expected a 4x4 array of numbers");
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r) {
    const json& row = j[std::size_t(r)];
    if (!row.is_array() || row.size() != 4) throw Error(file, where, "expected a 4x4 array of numbers");
    for (int c = 0; c < 4; ++c) {
      if (!row[std::size_t(c)].is_number()) throw Error(file, where, "expected a 4x4 array of numbers");
      m(r, c) = row[std::size_t(c)].get<double>();
    }
  }
  if (!m.allFinite()) throw Error(file, where, "matrix has non-finite entries");
  return m;
}

// A camera-to-world pose must be rigid for rays to be unit and lengths to mean anything. Blender writes
// float32 rotations (orthonormal to ~1e-7); 1e-4 separates that from a scaled or sheared matrix.
void check_rigid(const Eigen::Matrix4d& m, const std::string& file, const std::string& where) {
  const Eigen::Matrix3d r = m.block<3, 3>(0, 0);
  const double det = r.determinant();
  if (std::abs(det) < 1e-6) throw Error(file, where, "transform_matrix is singular (det " + std::to_string(det) + ")");
  if ((m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-6)
    throw Error(file, where, "transform_matrix last row is not (0, 0, 0, 1)");
  if (det < 0 || (r.transpose() * r - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() > 1e-4)
    throw Error(file, where, "transform_matrix is not a rigid camera-to-world transform (rotation + translation)");
}

}  // namespace

Eigen::Matrix4d pose_neus_to_world(const Eigen::Matrix4d& scale_mat, const Eigen::Matrix4d& c2w_neus) {
  double s;
  Eigen::Matrix3d r0;
  split_similarity(scale_mat, &s, &r0, "pose_neus_to_world");
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = r0 * c2w_neus.block<3, 3>(0, 0);
  m.block<3, 1>(0, 3) = scale_mat.block<3, 3>(0, 0) * c2w_neus.block<3, 1>(0, 3) + scale_mat.block<3, 1>(0, 3);
  return m;
}

Eigen::Matrix4d pose_world_to_neus(const Eigen::Matrix4d& scale_mat, const Eigen::Matrix4d& c2w_world) {
  double s;
  Eigen::Matrix3d r0;
  split_similarity(scale_mat, &s, &r0, "pose_world_to_neus");
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = r0.transpose() * c2w_world.block<3, 3>(0, 0);
  m.block<3, 1>(0, 3) = r0.transpose() * (c2w_world.block<3, 1>(0, 3) - scale_mat.block<3, 1>(0, 3)) / s;
  return m;
}

Eigen::Matrix4d estimate_scale_mat(const std::vector<Eigen::Matrix4d>& c2w_world) {
  // The point c minimizing sum_i |(I - z_i z_i^T)(c - o_i)|^2: normal equations A c = b.
  Eigen::Matrix3d a = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const Eigen::Matrix4d& m : c2w_world) {
    const Eigen::Vector3d z = m.block<3, 1>(0, 2).normalized(), o = m.block<3, 1>(0, 3);
    const Eigen::Matrix3d p = Eigen::Matrix3d::Identity() - z * z.transpose();
    a += p;
    b += p * o;
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(a);
  if (c2w_world.size() < 2 || !(eig.eigenvalues()[0] > 1e-6 * eig.eigenvalues()[2]))
    throw Error("cannot normalize the cameras: their optical axes are (nearly) parallel, so they have no common "
                "look-at point (forward-facing captures are unsupported)");
  const Eigen::Vector3d c = a.ldlt().solve(b);
  double mean = 0;
  for (const Eigen::Matrix4d& m : c2w_world) {
    const Eigen::Vector3d to_c = c - m.block<3, 1>(0, 3);
    if (!(to_c.dot(m.block<3, 1>(0, 2)) > 0))
      throw Error("cannot normalize the cameras: the least-squares look-at point is behind a camera "
                  "(only captures looking inwards at one object are supported)");
    mean += to_c.norm();
  }
  mean /= double(c2w_world.size());
  Eigen::Matrix4d s = Eigen::Matrix4d::Identity();
  s.block<3, 3>(0, 0) *= mean / kNeusCameraDistance;
  s.block<3, 1>(0, 3) = c;
  return s;
}

Dataset read_nerf_synthetic(const std::string& dir, const std::string& split) {
  const std::string jpath = (fs::path(dir) / ("transforms_" + split + ".json")).string();
  if (!fs::exists(jpath)) throw Error(jpath, "", "no such file (expected a NeRF-synthetic transforms file)");
  json j;
  try {
    j = json::parse(read_file(jpath));
  } catch (const json::parse_error& e) {
    throw Error(jpath, "byte " + std::to_string(e.byte), std::string("malformed JSON: ") + e.what());
  } catch (const json::exception& e) {  // a number too large for a double (out_of_range 406)
    throw Error(jpath, "", std::string("malformed JSON: ") + e.what());
  }
  if (!j.is_object()) throw Error(jpath, "", "expected a JSON object at the top level");
  if (!j.contains("camera_angle_x") || !j["camera_angle_x"].is_number())
    throw Error(jpath, "camera_angle_x", "missing or not a number");
  const double fov_x = j["camera_angle_x"].get<double>();
  if (!(fov_x > 0 && fov_x < std::numbers::pi)) throw Error(jpath, "camera_angle_x", "expected radians in (0, pi)");
  if (!j.contains("frames") || !j["frames"].is_array() || j["frames"].empty())
    throw Error(jpath, "frames", "missing, not an array, or empty");

  Dataset ds;
  ds.kind = "nerf_synthetic";
  std::vector<Eigen::Matrix4d> c2w_world;  // OpenCV axes
  const json& frames = j["frames"];
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const std::string where = "frames[" + std::to_string(i) + "]";
    const json& f = frames[i];
    if (!f.is_object() || !f.contains("file_path") || !f["file_path"].is_string())
      throw Error(jpath, where, "missing file_path (a string)");
    if (!f.contains("transform_matrix")) throw Error(jpath, where, "missing transform_matrix");
    const Eigen::Matrix4d gl = matrix_from_json(f["transform_matrix"], jpath, where + ".transform_matrix");
    check_rigid(gl, jpath, where + ".transform_matrix");
    c2w_world.push_back(opengl_to_opencv(gl));

    fs::path ip = fs::path(dir) / f["file_path"].get<std::string>();
    if (!ip.has_extension()) ip += ".png";
    const std::string ipath = ip.lexically_normal().string();
    const std::string iwhere = where + " of " + jpath;
    if (!fs::is_regular_file(ip)) throw Error(ipath, iwhere, "image file not found");
    Image8 img = read_png(ipath);
    if (img.channels != 3 && img.channels != 4)
      throw Error(ipath, iwhere, "expected an RGB or RGBA image, found " + std::to_string(img.channels) + " channels");
    if (!ds.images.empty()) {
      const Image8& f0 = ds.images.front();
      if (img.width != f0.width || img.height != f0.height)
        throw Error(ipath, iwhere, "image size " + std::to_string(img.width) + "x" + std::to_string(img.height) +
                                       " differs from frame 0's " + std::to_string(f0.width) + "x" +
                                       std::to_string(f0.height));
      if (img.channels != f0.channels)
        throw Error(ipath, iwhere, std::to_string(img.channels) + " channels, frame 0 has " +
                                       std::to_string(f0.channels));
    }
    if (img.channels == 4) {  // NeRF-synthetic's alpha is the object mask
      Image8 m{img.width, img.height, 1, std::vector<std::uint8_t>(std::size_t(img.width) * img.height)};
      for (std::size_t p = 0; p < m.data.size(); ++p) m.data[p] = img.data[p * 4 + 3];
      ds.masks.push_back(std::move(m));
    }
    ds.images.push_back(std::move(img));
    ds.names.push_back(ipath);
  }

  if (j.contains("mneu_scale_mat")) {
    ds.scale_mat = matrix_from_json(j["mneu_scale_mat"], jpath, "mneu_scale_mat");
    double s;
    Eigen::Matrix3d r0;
    try {
      split_similarity(ds.scale_mat, &s, &r0, jpath);
    } catch (const Error& e) {
      throw Error(jpath, "mneu_scale_mat", e.detail);
    }
  } else {
    try {
      ds.scale_mat = estimate_scale_mat(c2w_world);
    } catch (const Error& e) {
      throw Error(jpath, "frames", e.detail);
    }
  }
  const int w = ds.images.front().width, h = ds.images.front().height;
  for (const Eigen::Matrix4d& m : c2w_world) ds.cameras.push_back(pinhole_camera(w, h, fov_x, pose_world_to_neus(ds.scale_mat, m)));
  return ds;
}

void write_nerf_synthetic(const std::string& dir, const Dataset& ds, const std::string& split) {
  const std::string jpath = (fs::path(dir) / ("transforms_" + split + ".json")).string();
  const std::size_t n = ds.cameras.size();
  if (n == 0) throw Error(jpath, "", "dataset has no cameras");
  {
    double s;
    Eigen::Matrix3d r0;
    split_similarity(ds.scale_mat, &s, &r0, jpath);
  }
  if (ds.images.size() != n || (!ds.masks.empty() && ds.masks.size() != n))
    throw Error(jpath, "", "dataset has " + std::to_string(n) + " cameras, " + std::to_string(ds.images.size()) +
                               " images and " + std::to_string(ds.masks.size()) + " masks");
  // The format has one camera_angle_x and fixes the principal point at the centre (fx = fy).
  const Camera& c0 = ds.cameras.front();
  const double fov_x = 2.0 * std::atan(0.5 * c0.width / c0.fx);
  for (std::size_t i = 0; i < n; ++i) {
    const Camera& c = ds.cameras[i];
    const Image8& im = ds.images[i];
    const std::string where = "view " + std::to_string(i);
    if (c.width != c0.width || c.height != c0.height || im.width != c.width || im.height != c.height ||
        (im.channels != 3 && im.channels != 4))
      throw Error(jpath, where, "camera and image sizes must all agree (RGB or RGBA images)");
    if (!ds.masks.empty() && (ds.masks[i].width != c.width || ds.masks[i].height != c.height || ds.masks[i].channels != 1))
      throw Error(jpath, where, "mask must be 1 channel of the image's size");
    const double tol = 1e-9 * c.fx;
    if (std::abs(c.fx - c0.fx) > tol || std::abs(c.fy - c.fx) > tol || std::abs(c.cx - 0.5 * c.width) > 1e-9 ||
        std::abs(c.cy - 0.5 * c.height) > 1e-9)
      throw Error(jpath, where, "NeRF-synthetic needs one fov for all cameras, fx = fy and the principal point at "
                                "(width/2, height/2)");
  }
  try {
    fs::create_directories(fs::path(dir) / split);
  } catch (const fs::filesystem_error& e) {
    throw Error((fs::path(dir) / split).string(), "", std::string("cannot create directory: ") + e.what());
  }

  json frames = json::array();
  for (std::size_t i = 0; i < n; ++i) {
    const std::string rel = split + "/r_" + std::to_string(i);
    Image8 out = ds.images[i];
    if (!ds.masks.empty()) {  // alpha carries the mask
      const Image8& src = ds.images[i];
      out.channels = 4;
      out.data.assign(std::size_t(src.width) * src.height * 4, 0);
      for (std::size_t p = 0; p < ds.masks[i].data.size(); ++p) {
        for (int c = 0; c < 3; ++c) out.data[p * 4 + c] = src.data[p * std::size_t(src.channels) + c];
        out.data[p * 4 + 3] = ds.masks[i].data[p];
      }
    }
    write_png((fs::path(dir) / (rel + ".png")).string(), out);
    const Eigen::Matrix4d world = pose_neus_to_world(ds.scale_mat, ds.cameras[i].c2w);
    frames.push_back({{"file_path", "./" + rel}, {"rotation", 0.0}, {"transform_matrix", matrix_to_json(opencv_to_opengl(world))}});
  }
  json j;
  j["camera_angle_x"] = fov_x;
  j["frames"] = std::move(frames);
  j["mneu_scale_mat"] = matrix_to_json(ds.scale_mat);  // world = mneu_scale_mat * NeuS space
  write_file_atomic(jpath, j.dump(2) + "\n");  // last: every image it names exists
}

Dataset make_scene_dataset(const ProceduralScene& scene, const std::vector<Camera>& cameras,
                           const SceneDatasetOptions& opt) {
  Dataset ds;
  ds.kind = "scene";
  ds.scale_mat = opt.scale_mat;
  for (const Camera& c : cameras) {
    Image8 mask;
    ds.images.push_back(render_scene(scene, c, opt.white_background, &mask));
    ds.masks.push_back(std::move(mask));
    ds.cameras.push_back(c);
  }
  return ds;
}

Dataset make_scene_dataset(const ProceduralScene& scene, int views, int width, int height, std::uint64_t seed,
                           const SceneDatasetOptions& opt) {
  std::uint64_t state = seed;
  const double phase = 2.0 * std::numbers::pi * uniform01(&state);
  return make_scene_dataset(scene, sphere_cameras(views, opt.radius, width, height, opt.fov_x, phase), opt);
}

void write_scene_dataset(const std::string& dir, const ProceduralScene& scene, int train_views, int test_views,
                         int width, int height, std::uint64_t seed, const SceneDatasetOptions& opt) {
  write_nerf_synthetic(dir, make_scene_dataset(scene, train_views, width, height, seed, opt), "train");
  std::uint64_t state = seed;
  uniform01(&state);  // the train phase
  const double az0 = 360.0 * uniform01(&state);
  const std::vector<Camera> test =
      orbit_cameras(test_views, opt.radius, 30.0, width, height, opt.fov_x, az0);
  write_nerf_synthetic(dir, make_scene_dataset(scene, test, opt), "test");
}

}  // namespace mneu
