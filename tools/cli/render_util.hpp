#pragma once
// tools/cli/render_util.hpp: what `mneu render` and `mneu motion` share about image renders: the orbit
// defaults, --size parsing, dataset cameras resampled to a size, and colour -> PNG.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <mneu/core/image.hpp>
#include <mneu/core/tensor.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/render.hpp>

#include <CLI/CLI.hpp>

namespace mneu::cli {

// --sampler exact|fast on every command that renders (field/render.hpp: Sampler).
inline void add_sampler_option(CLI::App& sub, std::string& value) {
  sub.add_option("--sampler", value,
                 "fast (default: NeuS's sample distances bit for bit, networks evaluated only where a sample can "
                 "matter) or exact (NeuS's renderer bit for bit)")
      ->check(CLI::IsMember({"fast", "exact"}))
      ->capture_default_str();
}
inline Sampler sampler_of(const std::string& value) { return value == "exact" ? Sampler::exact : Sampler::fast; }

// Orbit defaults: the distance and field of view of the procedural scene's cameras
// (SceneDatasetOptions: the object, r <= 0.68, fills about half the width), 30 degrees above the
// equator like the NeRF-synthetic test turntables.
constexpr double kOrbitRadius = kNeusCameraDistance;  // 2.5 NeuS units
constexpr double kOrbitFov = 0.9;                     // radians, horizontal
constexpr double kOrbitElevation = 30.0;              // degrees

// "WxH" with positive integers up to 16384; false otherwise.
inline bool parse_size(const std::string& s, int& w, int& h) {
  const auto x = s.find('x');
  if (x == std::string::npos) return false;
  try {
    std::size_t a = 0, b = 0;
    w = std::stoi(s.substr(0, x), &a);
    h = std::stoi(s.substr(x + 1), &b);
    return a == x && b == s.size() - x - 1 && w > 0 && h > 0 && w <= 16384 && h <= 16384;
  } catch (const std::exception&) {
    return false;
  }
}

// The same cameras on a w x h pixel grid (intrinsics scaled).
inline void resample_cameras(std::vector<Camera>& cams, int w, int h) {
  for (Camera& c : cams) {
    const double sx = double(w) / c.width, sy = double(h) / c.height;
    c.fx *= sx, c.cx *= sx, c.fy *= sy, c.cy *= sy;
    c.width = w, c.height = h;
  }
}

// N x 3 colours in [0,1] (row-major pixels) -> 8-bit RGB.
inline Image8 to_png(const Tensorf& rgb, int w, int h) {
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
