#pragma once
// optim/metrics.hpp: how well an edit did.
//
// Preservation: the edited model should render like the source model wherever the edit is not.
// preservation_psnr renders both models from `views` cameras on a sphere (sphere_cameras: a Fibonacci
// lattice of radius `radius` looking at the origin) at width x height pixels and measures the PSNR
// (peak 1, display colours) over the pixels whose rays stay farther than `margin` from every point of the
// edited region (rays_near_points). The region is given as points (NeuS space): edit_region_points takes
// the changed target vertices (moved, added, painted) and the changed source vertices (moved, removed)
// of an EditDiff; scripted edits give theirs directly.
#include <cstdint>
#include <vector>

#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu::optim {

// Chamfer distance between two SURFACES (the metric of a geometry edit): n area-uniform samples of a
// (mesh/sample.hpp), each one's squared distance to the closest point on b's triangles (exact,
// closest_surface_points), averaged; the same from b to a; the sum. Unlike the loss (extracted VERTICES
// against target samples, mesh/chamfer.hpp), it has no floor from the vertex spacing: two triangulations
// of the same surface measure ~0, and a surface moved by h along its normal measures ~2 h^2. Both meshes
// valid, with faces and non-zero area (Error otherwise). Deterministic for a seed.
struct SurfaceChamfer {
  double a_to_b = 0, b_to_a = 0;  // mean squared distances
  double total() const { return a_to_b + b_to_a; }
};
SurfaceChamfer surface_chamfer(const Mesh& a, const Mesh& b, std::int64_t samples = 100000, std::uint64_t seed = 7);

Tensorf edit_region_points(const Mesh& source, const Mesh& target, const EditDiff& diff);

// 1 for each ray (N x 6, unit or not) that comes within `margin` of some point: distance from the point
// to the half-line o + t d, t >= 0. Points are first merged on a grid of margin / 4 (the test then uses
// margin + the cell's half diagonal, so it never misses a point: conservative). Parallel, deterministic.
std::vector<std::uint8_t> rays_near_points(const Tensorf& rays, const Tensorf& points, float margin);

struct PreservationOptions {
  int views = 6;
  int width = 64, height = 64;
  double radius = 2.5;
  double fov_x = 0.9;
  float margin = 0.1f;  // NeuS units
  RenderOptions render;
};

struct PreservationReport {
  double psnr = 0;    // dB over the kept pixels (capped at 100 when identical)
  double mse = 0;
  std::int64_t pixels_kept = 0, pixels_total = 0;
  // The same over the kept pixels that show the object (opacity > 0.5 in either render): the background
  // of a scene without a background network renders identically, so `psnr` alone flatters an edit that
  // changes the object's colours away from the edit. 0 (and object_pixels_kept 0) when none is kept.
  double object_psnr = 0;
  std::int64_t object_pixels_kept = 0;
  int views = 0, width = 0, height = 0;
  double radius = 0;
  float margin = 0;
  std::int64_t region_points = 0;  // the edited region's points (set by the caller that chose them)
};

PreservationReport preservation_psnr(const NeusModel& source, const NeusModel& edited, const Tensorf& region,
                                     const PreservationOptions& opt = {});

}  // namespace mneu::optim
