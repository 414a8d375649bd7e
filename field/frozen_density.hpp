#pragma once
// field/frozen_density.hpp: the frozen-density fast path of colour editing (DESIGN.md "Frozen density
// means cached rays").
//
// While only the colour network trains, everything a NeuS render computes from the SDF network, the
// variance and the background NeRF is fixed: sample positions, weights w_i, SDF gradients (the colour
// network's "normal" input), view directions and SDF features. freeze_rays computes them once per ray
// with the renderer's equations (field/render.hpp: its placement, which is the fast sampler's grid
// placement by default and NeuS's own distances with Sampler::exact or grid_placement = false; then the
// alpha / cumprod of render_core, background mixing outside the unit sphere), and keeps only the samples that
//   - take their colour from the colour network (all inner samples without a background NeRF; those with
//     |x| < 1 with one, as the renderer mixes), and
//   - have weight w_i >= min_weight, and
//   - are not among the lightest of their ray that `budget` drops: of the samples left, the lightest go
//     (lightest first) while the dropped weight mass of the ray stays at most budget (0: none).
// Per ray it records the weight mass of the dropped colour-network samples (`dropped`) and the frozen
// colour of everything that is not the colour network (background-NeRF samples, the white background):
//   colour(ray) = constant_rgb(ray) + sum_{kept i} w_i c_theta(x_i, d, n_i, f_i).
// Colours lie in [0,1], so |colour_full - colour_cached| <= dropped(ray) in every channel (plus float
// rounding): that is the bound the tests check. min_weight = 0 and budget = 0 keep every sample (exact).
// A budget bounds the cache's colour error per ray directly (the colour edit uses 1e-3, the render's
// refine_budget); min_weight alone bounds each dropped sample, not their sum.
//
// Per step only the colour network runs, on the kept samples of the rays of the batch, with the tape:
// frozen_colour (R' x 3) reaches the colour parameters and nothing else.
#include <cstdint>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>

namespace mneu {

struct FrozenRays {
  Eigen::Index n_rays = 0;
  // Kept samples, ray by ray in ray order: samples of ray r are rows offset[r] .. offset[r + 1].
  Tensorf points;    // K x 3 (NeuS space)
  Tensorf normals;   // K x 3, raw SDF gradient
  Tensorf dirs;      // K x 3, ray direction
  Tensorf features;  // K x d_feature
  Tensorf weights;   // K x 1
  std::vector<Eigen::Index> offset;  // n_rays + 1
  Tensorf constant_rgb;  // n_rays x 3: frozen colour (background NeRF, white background)
  Tensorf dropped;       // n_rays x 1: weight mass of the dropped colour-network samples
  Tensorf depth;         // n_rays x 1: the renderer's depth (all samples)
  Tensorf weight_sum;    // n_rays x 1
  std::int64_t total_samples = 0;  // colour-network samples before pruning
  // The SDF evaluations freezing took: to place samples (NeuS's up-sampling, or the fast sampler's
  // values at placed samples), and with gradient and feature at shaded samples.
  std::int64_t placement_sdf = 0, shading_sdf = 0;

  Eigen::Index kept() const { return points.rows(); }
};

// rays: N x 6 as render_rays; opt.perturb is ignored (off). Deterministic, parallel over fixed ray chunks.
FrozenRays freeze_rays(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt,
                       float min_weight = 1e-4f, float budget = 0.f);

// Colours of all cached rays without the tape (N x 3).
Tensorf frozen_colour_infer(const NeusModel& model, const FrozenRays& fr);

// Colours of the rays `ray_ids` (in that order, repeats allowed; empty = all rays) with the tape:
// R' x 3, a function of the colour network's parameters only (points, normals, features are constants).
ad::Var<float> frozen_colour(const NeusModel& model, const FrozenRays& fr,
                             const std::vector<Eigen::Index>& ray_ids = {});

}  // namespace mneu
