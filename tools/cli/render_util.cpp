#include "render_util.hpp"

#include <algorithm>
#include <cmath>
#include <sstream>

#include <Eigen/Geometry>

#include <mneu/core/error.hpp>
#include "options.hpp"

namespace mneu::cli {

namespace {

const std::vector<Choice>& axis_choices() {
  static const std::vector<Choice> c = {{"z", {"+z"}}, {"y", {"+y"}}, {"x", {"+x"}}, {"-z"}, {"-y"}, {"-x"}};
  return c;
}

// The rotation taking +z to the axis `up`.
Eigen::Matrix3d rotation_to(const std::string& up) {
  const double h = M_PI / 2;
  if (up == "-z") return Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).toRotationMatrix();
  if (up == "y") return Eigen::AngleAxisd(-h, Eigen::Vector3d::UnitX()).toRotationMatrix();
  if (up == "-y") return Eigen::AngleAxisd(h, Eigen::Vector3d::UnitX()).toRotationMatrix();
  if (up == "x") return Eigen::AngleAxisd(h, Eigen::Vector3d::UnitY()).toRotationMatrix();
  if (up == "-x") return Eigen::AngleAxisd(-h, Eigen::Vector3d::UnitY()).toRotationMatrix();
  return Eigen::Matrix3d::Identity();
}

}  // namespace

void bind_views(CLI::App& sub, ViewOptions& v) {
  const std::string g = "Cameras";
  opt(sub, "--orbit", v.orbit, "render K views on a circle around the object (view_NNN.png)").min(1).group(g);
  opt(sub, "--radius", v.radius, "orbit: camera distance from the centre, NeuS units (the unit sphere is the object's)")
      .above(1).group(g);
  opt(sub, "--elevation", v.elevation, "orbit: degrees above the plane perpendicular to the up axis").range(-90, 90).group(g);
  opt(sub, "--fov", v.fov, "orbit: horizontal field of view, radians").above(0).below(3.1).group(g);
  opt(sub, "--orbit-up", v.up, "orbit: the world's up axis, which the orbit circles and the cameras keep up")
      .choices(axis_choices()).group(g);
  opt(sub, "--dataset", v.dataset, "render the cameras of a dataset folder (NeRF-synthetic, or NeuS/IDR with "
      "cameras_sphere.npz)").group(g);
  opt(sub, "--split", v.split, "NeRF-synthetic split (transforms_<split>.json)").group(g);
  opt(sub, "--cameras", v.cameras, "only these cameras of the orbit or dataset, by index: 0,5,10 or 0-3,8 (files keep "
      "the index: view_005.png)").group(g);
  opt(sub, "--size", v.size, "image size WxH or N (N x N); orbit default 200x150, dataset default its own size")
      .group(g);
}

std::vector<int> parse_indices(const std::string& s, int count, const std::string& what) {
  std::vector<int> out;
  std::stringstream ss(s);
  std::string tok;
  auto bad = [&](const std::string& why) {
    return UsageError("--cameras '" + s + "': " + why + " (expected indices such as 0,5,10 or 0-3,8 below " +
                      std::to_string(count) + ", the number of " + what + ")");
  };
  while (std::getline(ss, tok, ',')) {
    const auto dash = tok.find('-', 1);
    try {
      std::size_t p = 0, q = 0;
      const int a = std::stoi(tok.substr(0, dash), &p);
      const int b = dash == std::string::npos ? a : std::stoi(tok.substr(dash + 1), &q);
      if (p != tok.substr(0, dash).size() || (dash != std::string::npos && q != tok.size() - dash - 1))
        throw std::invalid_argument(tok);
      if (a < 0 || b < a) throw bad("'" + tok + "' is not an index or a rising range");
      if (b >= count) throw bad("index " + std::to_string(b) + " does not exist");
      for (int i = a; i <= b; ++i)
        if (std::find(out.begin(), out.end(), i) == out.end()) out.push_back(i);
    } catch (const std::logic_error&) {
      throw bad("'" + tok + "' is not a whole number");
    }
  }
  if (out.empty()) throw bad("no index given");
  return out;
}

std::vector<Camera> orbit_cameras_about(const std::string& up, int k, double radius, double elevation_deg, int width,
                                        int height, double fov_x) {
  std::vector<Camera> cams = orbit_cameras(k, radius, elevation_deg, width, height, fov_x);
  if (up == "z") return cams;
  const Eigen::Matrix3d R = rotation_to(up);
  for (Camera& c : cams) {
    const Eigen::Vector3d eye = R * c.c2w.block<3, 1>(0, 3);
    c = look_at(eye, Eigen::Vector3d::Zero(), R.col(2), width, height, fov_x);
  }
  return cams;
}

Views make_views(const ViewOptions& v) {
  if ((v.orbit > 0) == !v.dataset.empty()) throw UsageError("give one of --orbit K or --dataset DIR");
  int w = kOrbitWidth, h = kOrbitHeight;
  if (!v.size.empty() && !parse_size(v.size, w, h))
    throw UsageError("--size must be WxH or N with whole numbers from 1 to 16384, e.g. 320x240 (got '" + v.size + "')");
  Views out;
  if (v.orbit > 0) {
    out.cams = orbit_cameras_about(v.up, v.orbit, v.radius, v.elevation, w, h, v.fov);
    out.source = "orbit about " + std::string(v.up[0] == '-' ? "" : "+") + v.up;
  } else {
    const Dataset ds = read_dataset(v.dataset, v.split);  // NeRF-synthetic or NeuS/IDR
    out.cams = ds.cameras;
    if (!v.size.empty()) resample_cameras(out.cams, w, h);  // same cameras, resampled pixel grid
    out.source = v.dataset + (ds.kind == "nerf_synthetic" ? " (" + v.split + ")" : "");
    out.scale_mat = ds.scale_mat;
  }
  std::vector<int> idx(out.cams.size());
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = int(i);
  if (!v.cameras.empty())
    idx = parse_indices(v.cameras, int(out.cams.size()), v.orbit > 0 ? "orbit views" : "the dataset's cameras");
  std::vector<Camera> picked;
  for (int i : idx) picked.push_back(out.cams[std::size_t(i)]);
  out.cams = std::move(picked);
  out.index = std::move(idx);
  return out;
}

RenderResult render_view(const NeusModel& model, const Tensorf& rays, const RenderOptions& ro, std::uint64_t seed,
                         const std::string& stage, bool quiet) {
  CountProgress pr(stage, "rays", quiet);
  RenderOptions rv = ro;
  rv.progress = pr.callback();
  RenderResult r = render_rays(model, rays, rv, seed);
  pr.clear();
  return r;
}

bool parse_size(const std::string& s, int& w, int& h) {
  const auto x = s.find('x');
  try {
    std::size_t a = 0, b = 0;
    if (x == std::string::npos) {
      w = h = std::stoi(s, &a);
      return a == s.size() && w > 0 && w <= 16384;
    }
    w = std::stoi(s.substr(0, x), &a);
    h = std::stoi(s.substr(x + 1), &b);
    return a == x && b == s.size() - x - 1 && w > 0 && h > 0 && w <= 16384 && h <= 16384;
  } catch (const std::exception&) {
    return false;
  }
}

void resample_cameras(std::vector<Camera>& cams, int w, int h) {
  for (Camera& c : cams) {
    const double sx = double(w) / c.width, sy = double(h) / c.height;
    c.fx *= sx, c.cx *= sx, c.fy *= sy, c.cy *= sy;
    c.width = w, c.height = h;
  }
}

Image8 to_png(const Tensorf& rgb, int w, int h) {
  Image8 img;
  img.width = w;
  img.height = h;
  img.channels = 3;
  img.data.resize(std::size_t(w) * h * 3);
  for (Eigen::Index i = 0; i < rgb.rows(); ++i)
    for (int c = 0; c < 3; ++c)
      img.data[std::size_t(i) * 3 + c] = std::uint8_t(std::lround(std::clamp(rgb(i, c), 0.f, 1.f) * 255.f));
  return img;
}

}  // namespace mneu::cli
