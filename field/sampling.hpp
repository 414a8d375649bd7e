#pragma once
// field/sampling.hpp: where along each ray NeuS puts its samples (renderer.py: near/far from the unit
// sphere, n_samples uniform ones, then up_sample_steps rounds of n_importance / up_sample_steps samples
// drawn by NeRF's deterministic inverse-CDF sampler from the weights of the current ones at
// inv_s = 64 * 2^i), and the background's distances beyond the sphere.
//
// The placement needs the SDF at every current sample for every round's weights. With a SurfaceBound
// (field/surface_bound.hpp) most of those evaluations can be skipped WITHOUT changing one bit of the
// placed distances, because an up-sampling weight is needed only through w + 1e-5:
//  - an interval whose two SDF estimates are provably >= 17.5 / inv_s (in front of the surface, far from
//    it) has exactly render_core.hpp's empty alpha, whatever the SDF values inside the bounds are;
//  - once the transmittance is below 1e-13 (past the first crossing), every later weight is below half
//    an ulp of 1e-5 and w + 1e-5 rounds to exactly 1e-5.
// So rays are walked front to back; an SDF value is evaluated only when an interval that is neither
// provably empty nor spent depends on it (interval k reads samples k - 1, k and k + 1 through its
// mid-point and its cosine estimate), in rounds batched over the chunk's rays.
// Without a bound every value is evaluated, in one batch per round, as NeuS does.
#include <cstdint>
#include <vector>

#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/warp.hpp>

namespace mneu {

class SurfaceBound;
struct RenderOptions;

// Sample distances of R rays (units of |d|).
struct RaySamples {
  Tensorf z;      // R x (n_samples + n_importance), sorted
  Tensorf z_out;  // R x n_outside, sorted; empty without background samples
  // The SDF at the samples z where the placement evaluated it (NaN elsewhere: skipped, or placed by the
  // last round, which needs no value). The renderer's own sample points are the mid-points of z.
  Tensorf sdf;
  std::int64_t evaluated = 0;  // SDF evaluations the placement made
};

namespace sampling {

// torch.linspace(a, b, n) in float, as the reference computes it.
std::vector<float> linspace(float a, float b, int n);

// Counter-based uniform numbers in [0, 1) for the stratified jitter: splitmix64 of (seed, chunk, k).
struct JitterStream {
  std::uint64_t s;
  JitterStream(std::uint64_t seed, std::uint64_t chunk);
  double next();
};

// The SDF alone at points (placement), through the warp when there is one: points the warp marks
// empty take the warp's sdf and are not sent to the network.
Tensorf sdf_at(const NeusModel& model, const Tensorf& points, const PointWarp* warp);

// Places the samples of rays (R x 6) as NeuS does. `bound` may be null (every value evaluated); with a
// warp it must be null (the bound is of the unwarped field). With a bound and opt.grid_placement, the
// values placement reads are the bound's interpolated grid (the network only outside the grid), and
// RaySamples::sdf holds only network values (NaN elsewhere). Deterministic; the jitter (opt.perturb)
// of chunk `chunk_index` is seeded by (seed, chunk_index).
RaySamples place(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, int n_outside,
                 const SurfaceBound* bound, std::uint64_t seed, std::uint64_t chunk_index);

// One chunk's rays placed in parts of equal sample count: `rows` are the part's rays (rows of `rays`).
// With grid placement (a bound, opt.grid_placement, up-sampling, no warp), each ray is placed on the
// grid with n_importance up-sampled samples and its render on the grid's values (depth and weight sum
// at the model's inv_s) checked: a ray that passes a positive minimum of the grid's SDF where the bound
// allows the surface (before that render's transmittance falls to opt.fast_check: a graze, or a thin
// part the grid rounds off) is not settled by the grid and is placed again on the network's values
// (NeuS's own distances, as grid_placement = false), as the last network_rows rays of the part with
// NeuS's count. With 0 < opt.fast_importance < opt.n_importance the others are placed on the grid with
// fast_importance samples too, and keep them (a part of their own) where their grid render changes by
// at most opt.fast_check; the rest keep n_importance. Otherwise one part, as place(). The first
// part's `evaluated` counts the network evaluations of every placement made.
struct PlacedPart {
  std::vector<Eigen::Index> rows;
  RaySamples rs;
  Eigen::Index network_rows = 0;  // its last rays, placed on the network's values (rays the grid does not settle)
};
std::vector<PlacedPart> place_parts(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, int n_outside,
                                    const SurfaceBound* bound, std::uint64_t seed, std::uint64_t chunk_index);

}  // namespace sampling
}  // namespace mneu
