#pragma once
// extract/raster.hpp: a small z-buffer rasterizer for looking at meshes (the demo's contact sheet, tests).
//
// Pixel convention as field/camera.hpp: pixel (px, py) samples the ray through (px, py) itself, so a
// rasterized mesh lines up with a volume render from the same camera. Triangles are drawn from both sides;
// colour = vertex colour (or a neutral grey when the mesh has none) interpolated barycentrically, times a
// head-light shade 0.35 + 0.65 |n . d| (n the face normal, d the viewing ray) so shape reads without
// lights. Pixels no triangle covers get `background`. Deterministic (rows in fixed chunks, each pixel
// owned by one task).
#include <array>

#include <mneu/core/image.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

struct RasterOptions {
  std::array<float, 3> background{0.f, 0.f, 0.f};
  bool shade = true;
};

// RGB image of camera size; coverage (optional) gets 1 where a triangle was drawn, 0 elsewhere.
Image8 rasterize_mesh(const Mesh& mesh, const Camera& cam, const RasterOptions& opt = {},
                      std::vector<std::uint8_t>* coverage = nullptr);

}  // namespace mneu
