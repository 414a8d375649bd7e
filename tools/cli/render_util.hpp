#pragma once
// tools/cli/render_util.hpp: what the commands that render images share: the cameras (an orbit about
// any axis, or a dataset's cameras, all or some), --size, rendering a view in blocks with a progress line,
// and colour -> PNG.
//
//   ViewOptions v;  bind_views(sub, v);                  // --orbit --dataset --cameras --size ...
//   const Views views = make_views(v);                   // after parsing: checks, reads the dataset
//   render_view(model, camera_rays(views.cams[i]), ro, seed, "view 1/8", g.quiet)
#include <CLI/CLI.hpp>
#include <cstdint>
#include <string>
#include <vector>

#include <mneu/core/image.hpp>
#include <mneu/core/tensor.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include "progress.hpp"

namespace mneu::cli {

// Orbit defaults: the distance and field of view of the procedural scene's cameras
// (SceneDatasetOptions: the object, r <= 0.68, fills about half the width), 30 degrees above the
// equator like the NeRF-synthetic test turntables.
constexpr double kOrbitRadius = kNeusCameraDistance;  // 2.5 NeuS units
constexpr double kOrbitFov = 0.9;                     // radians, horizontal
constexpr double kOrbitElevation = 30.0;              // degrees
constexpr int kOrbitWidth = 200, kOrbitHeight = 150;

// Which cameras a render uses: an orbit, or a dataset's cameras; --cameras picks some of them.
struct ViewOptions {
  int orbit = 0;
  double radius = kOrbitRadius, elevation = kOrbitElevation, fov = kOrbitFov;
  std::string up = "z";  // the orbit's axis: x, y, z, -x, -y, -z
  std::string dataset, split = "test", size, cameras;
};
// Declares --orbit, --radius, --elevation, --fov, --orbit-up, --dataset, --split, --cameras and --size.
// (--orbit-up, not --up: --up names the axes of a mesh file wherever a command reads or writes one.)
void bind_views(CLI::App& sub, ViewOptions& v);

struct Views {
  std::vector<Camera> cams;
  std::vector<int> index;   // each camera's index in the orbit or the dataset (file names keep it)
  std::string source;       // "orbit about +z" or "DIR (split)"
  std::optional<Eigen::Matrix4d> scale_mat;  // a dataset's NeuS -> world
};
// Checks the options (UsageError) and reads the dataset (Error naming its files) if one is given.
Views make_views(const ViewOptions& v);

// "0,5,10" or ranges "0-3,8" -> indices below `count`; UsageError otherwise.
std::vector<int> parse_indices(const std::string& s, int count, const std::string& what);

// k orbit cameras about the axis `up` (x, y, z, -x, -y, -z): on the circle of `radius` at `elevation_deg`
// above the plane through the origin perpendicular to it, looking at the origin with that axis up. +z is
// the library's orbit_cameras.
std::vector<Camera> orbit_cameras_about(const std::string& up, int k, double radius, double elevation_deg, int width,
                                        int height, double fov_x);

// Renders one view's rays with a progress line within it ("view 2/8 4096/30000 rays ..."; the library
// reports each chunk of rays, RenderOptions::progress), removed when the view is done.
RenderResult render_view(const NeusModel& model, const Tensorf& rays, const RenderOptions& ro, std::uint64_t seed,
                         const std::string& stage, bool quiet);

// "WxH" or "N" (N x N) with positive integers up to 16384; false otherwise.
bool parse_size(const std::string& s, int& w, int& h);

// The same cameras on a w x h pixel grid (intrinsics scaled).
void resample_cameras(std::vector<Camera>& cams, int w, int h);

// N x 3 colours in [0,1] (row-major pixels) -> 8-bit RGB.
Image8 to_png(const Tensorf& rgb, int w, int h);

}  // namespace mneu::cli
