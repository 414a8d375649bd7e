#pragma once
// field/render.hpp: NeuS's volume renderer (renderer.py of the reference), for inference and training.
// The equations are in render_core.hpp, the placement in sampling.hpp, the per-chunk walk in shading.hpp.
//
// Per ray (origin o, direction d, NeuS space): near/far from the unit sphere (mid = -(o.d)/(d.d), +-1),
// n_samples uniform samples (stratified jitter in training), then up_sample_steps rounds of
// n_importance/up_sample_steps samples drawn from the weights of the current samples with
// inv_s = 64 * 2^i (NeRF's deterministic inverse-CDF sampler), then render_core: alpha from the sdf at
// mid-interval points with the cos-anneal ratio, background NeRF outside the unit sphere (n_outside
// samples beyond far), weights = alpha * exclusive cumprod(1 - alpha + 1e-7).
// Outputs per ray: colour (R, G, B display values), depth = sum(weights * mid-sample distance),
// accumulated weight, normal = sum(weights * grad sdf) over samples inside the unit sphere.
#include <cstdint>
#include <functional>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/sampling.hpp>
#include <mneu/field/surface_bound.hpp>
#include <mneu/field/warp.hpp>

namespace mneu {

// The sampler: where the networks are evaluated along a ray (field/sampling.hpp, field/shading.hpp).
//  - exact: NeuS's own, bit for bit (the PyTorch fixtures and comparisons use it);
//  - fast: NeuS's placement procedure (64 uniform samples, four up-sampling steps) run on the surface
//    bound's grid (field/surface_bound.hpp, built once per model and cached): the SDF values that place
//    the samples are the grid's trilinear interpolation, so placement costs no network evaluation and
//    the samples fall where NeuS's would on the interpolated field. A ray that passes a surface the
//    grid leaves open (a positive minimum of the grid's SDF where the bound allows the surface: a
//    graze, or a thin part the grid rounds off, where the network may hold weight the grid shows none
//    of) is placed on the network's values instead, as with grid_placement = false
//    (RenderStats::network_placed). With `fast_importance` (32; 0: off) each other ray gets that many
//    up-sampled samples instead of NeuS's 64 where that changes its render on the grid's values (depth
//    and weight sum at the model's inv_s) by at most `fast_check`, as where a sharp surface is met
//    head-on; every later evaluation falls with their number (about 1.5x fewer on a sharp field), while
//    many rays of a soft field keep 64 (sampling::place_parts); the per-ray accuracy tests run with it
//    and with 0 (tests/field/test_sampler.cpp, tests/extract/; tools/bench/README.md
//    has the figures). With grid_placement = false, the
//    same sample distances as exact (bit for bit), with only the SDF evaluations the bound proves
//    unnecessary skipped. Then in render_core, samples whose alpha is provably
//    the empty-space constant are not evaluated, a ray stops once its transmittance is below
//    `termination`, the other samples get their alpha from the placement's SDF values along the ray,
//    and per ray only the heaviest are evaluated by the SDF and colour networks, until the weight left
//    without is at most `refine_budget`; a sample without a colour of its own takes that of the nearest
//    sample along the ray that has one (colour varies little between neighbouring samples: on the
//    sharp reference-size field the worst of 8 views went from 67 to 95 dB against exact,
//    tools/bench/README.md). RenderResult::dropped is the weight of those samples per ray (plus the
//    empty samples' and the terminated remainder): every colour lies in [0, 1], so it still bounds the
//    colour's error. With a warp the bound is not used (it is of the unwarped field); the rest is.
enum class Sampler { exact, fast };

struct RenderOptions {
  int n_samples = 64;
  int n_importance = 64;
  int up_sample_steps = 4;
  int n_outside = -1;             // background samples; -1 = 32 when the model has a background NeRF, else 0
  bool perturb = false;           // stratified jitter (training)
  bool white_background = false;  // colour += 1 - weight_sum
  float cos_anneal_ratio = 1.f;   // 1 for every render of a trained model
  int chunk_rays = 256;           // rays per task (fixed: results do not depend on threads)
  Sampler sampler = Sampler::fast;
  bool grid_placement = true;   // fast: place samples on the bound's grid values (false: NeuS's distances)
  int fast_importance = 32;     // fast with grid_placement: up-sampled samples of a ray that needs no more (0: n_importance)
  float fast_check = 2e-3f;     // ...: the largest change in its grid render's depth and weight sum that allows it
  float termination = 1e-4f;    // fast: transmittance at which a ray stops
  float refine_budget = 1e-3f;  // fast: per ray, weight left without a network evaluation (its colour a neighbour's)
  SurfaceBoundOptions bound;        // fast: the bound's grid
  // Called after each chunk of rays with (rays done, total), from whichever thread finished it (one
  // call at a time); for progress lines. Empty: none.
  std::function<void(std::int64_t done, std::int64_t total)> progress;
  // Rendering by bending (inference only: render_rays and place_samples; the training path ignores it).
  // With a warp, every sample x (posed space) is mapped to W(x) before the networks see it; the SDF
  // gradient used for the alpha's cos term and the normal output is J^T grad_src (posed space), the
  // colour network gets W(x), grad_src and the view direction J d rescaled to |d|; points the warp
  // marks empty take the warp's sdf and gradient and colour 0 (field/warp.hpp). nullptr: no warp, the
  // results are exactly those without this option. Not owned; must outlive the call.
  const PointWarp* warp = nullptr;
};

// What a render evaluated, summed over its rays (for benchmarks and reports).
struct RenderStats {
  std::int64_t rays = 0;
  std::int64_t placement_sdf = 0;  // SDF evaluations to place samples (and, fast, at placed samples for alphas)
  std::int64_t shading_sdf = 0;    // SDF + gradient + feature evaluations in render_core
  std::int64_t colour = 0;         // colour-network evaluations
  std::int64_t background = 0;     // background-NeRF evaluations
  std::int64_t terminated = 0;     // rays stopped early
  std::int64_t fewer_samples = 0;  // rays placed with fast_importance up-sampled samples (sampling::place_parts)
  std::int64_t network_placed = 0; // grid placement: rays the grid does not settle, placed on the network's values
  double max_dropped = 0;          // largest dropped weight of a ray
  double sum_dropped = 0;
};

struct RenderResult {
  Tensorf rgb;         // N x 3
  Tensorf depth;       // N x 1
  Tensorf weight_sum;  // N x 1
  Tensorf normal;      // N x 3
  Tensorf dropped;     // N x 1: weight whose colour was not computed but taken from a neighbour or left out (fast sampler; 0 for exact)
  RenderStats stats;
};

// rays: N x 6 (origin, direction; directions need not be unit: distances are in units of |d|, as NeuS).
// Deterministic; with perturb the jitter of chunk c is seeded by (seed, c).
RenderResult render_rays(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt,
                         std::uint64_t seed = 0);

// Sample distances per ray after up-sampling (R x (n_samples + n_importance)) and the background
// distances (R x n_outside), computed without the tape (field/sampling.hpp; with opt.sampler fast the
// model's surface bound skips evaluations, with grid_placement off the distances are the same). Every
// ray gets n_importance here; the renders' per-ray fast_importance is sampling::place_parts.
RaySamples place_samples(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt,
                         std::uint64_t seed, std::uint64_t chunk_index);

// Training render with the tape: colour reaches every network, the Eikonal term is NeuS's
// gradient_error (mean over samples with |x| < 1.2 of (|grad| - 1)^2).
// With opt.sampler fast, only the samples whose weight can matter are on the tape (train_render.cpp:
// the rest keep an alpha estimated from the placement's SDF values, without colour, within
// opt.termination and opt.refine_budget per ray, and the Eikonal term is over the kept samples and one
// in eight of the others);
// exact puts every sample on the tape, as renderer.py.
struct TrainRender {
  ad::Var<float> rgb;         // R x 3
  ad::Var<float> weight_sum;  // R x 1
  ad::Var<float> eikonal;     // 1 x 1
  std::int64_t samples = 0;           // samples of the batch's rays, background ones included
  std::int64_t taped_sdf = 0;         // of them, rendered by the SDF and colour networks on the tape
  std::int64_t taped_background = 0;  // rendered by the background NeRF on the tape
  std::int64_t taped_eikonal = 0;     // dropped samples on the SDF tape for the Eikonal term only (fast)
};
TrainRender render_rays_train(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt,
                              std::uint64_t seed);

int resolved_outside(const NeusModel& model, const RenderOptions& opt);

}  // namespace mneu
