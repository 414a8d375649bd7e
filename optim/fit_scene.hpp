#pragma once
// optim/fit_scene.hpp: a model of the built-in scene at any network size, fitted to the scene's exact
// geometry and colours rather than trained from images.
//
// Training the reference architecture (SDF 8 x 256) from images is days on 2 CPU cores; the editing
// benchmarks need a reference-size model OF THE SCENE (so the scripted edits have a knob to remove and a
// body to paint) in minutes. The scene's SDF and albedo are known in closed form (field/scene.hpp), so:
//   1. SDF network (from its geometric init): Adam on the L1 error to the scene's SDF,
//        mean |f(x) - sdf_scene(x)|,
//      at sdf_batch points per step: 3/4 near the surface (uniform points outside the scene projected
//      onto it along the exact normal, then moved along it by N(0, near_sigma)), 1/4 uniform in the
//      cube [-1, 1]^3. Learning rate: linear warm-up over the first 5%, then cosine to 5%.
//   2. Colour and SDF networks together: Adam on the L1 error to the scene's albedo at color_batch
//      surface points, seen from random directions on the hemisphere of the exact normal (the albedo
//      is view-independent), with the SDF network's own gradient (a constant input) and features (the
//      colour network reads them, so they must learn to carry the albedo, as in NeuS training), plus
//      stage 1's SDF term on a fresh batch, which keeps the geometry.
//   3. variance = log(inv_s) / 10 (a sharp, trained-looking value; the shipped small model has ~843).
// Deterministic (counter-based streams keyed by seed and step). The report's errors are measured on
// fresh points of the same distributions.
#include <cstdint>
#include <functional>

#include <mneu/field/model.hpp>
#include <mneu/field/scene.hpp>

namespace mneu::optim {

struct FitSceneOptions {
  long sdf_iters = 1500;
  int sdf_batch = 4096;
  double sdf_lr = 5e-4;
  float near_sigma = 0.02f;
  long color_iters = 600;
  int color_batch = 4096;
  double color_lr = 1e-3;
  float inv_s = 800.f;
  std::uint64_t seed = 0;
};

struct FitSceneProgress {
  const char* stage = "sdf";  // "sdf" or "colour"
  long iter = 0, iters = 0;
  float loss = 0;
};

struct FitSceneReport {
  double sdf_mae_near = 0;     // mean |f - sdf| on near-surface points (NeuS units)
  double sdf_mae_uniform = 0;  // ... on uniform points of the cube
  double color_mae = 0;        // mean |c - albedo| per channel at surface points
};

FitSceneReport fit_scene(NeusModel& model, const ProceduralScene& scene, const FitSceneOptions& opt = {},
                         const std::function<void(const FitSceneProgress&)>& progress = {});

}  // namespace mneu::optim
