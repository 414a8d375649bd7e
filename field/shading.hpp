#pragma once
// field/shading.hpp: render_core on one chunk of rays whose samples are placed (sampling.hpp): every
// sample's alpha, front to back, with the networks evaluated only where the result needs them.
// Inference (render.cpp) composites the result; the frozen-density cache (frozen_density.cpp) keeps its
// samples. Both see the same alphas, so the cache equals the render it stands for.
//
// The columns of a ray are NeuS's: its n inner samples (mid-points of the placed intervals; with a
// background NeRF those outside the unit sphere take the background's alpha and colour at the matching
// column of the sorted union of inner and background distances, as renderer.py mixes them), then the
// background samples beyond. Two modes:
//  - exact (ShadingOptions{} : prune off): every column evaluated, NeuS bit for bit (only values NeuS
//    multiplies by 0 are not computed: the SDF and colour network at inner samples the background
//    replaces, the background NeRF at inner samples inside the sphere);
//  - pruned: with a SurfaceBound, an inner sample whose alpha is provably render_core.hpp's empty alpha
//    is not evaluated (its alpha is exact, its colour and normal are dropped); the walk stops once the
//    transmittance is below `termination`. The other inner samples first get their alpha from the
//    placement's SDF values at the two ends of their interval (f at the mid-point as their mean, and
//    d . grad f as their difference over the interval: the SDF along the ray, to second order in the
//    interval, which NeuS's importance samples make short where the weight is); then per ray the
//    heaviest of them are evaluated by the networks, with their exact alphas, until the weight left
//    without a network evaluation is at most `refine_budget` (render) or every sample of weight >=
//    `refine_min_weight` is, or the weight left is at most a non-zero `refine_budget` (the frozen
//    cache). The weight whose colour was not computed is reported
//    per ray (`dropped`); colours lie in [0, 1], so with exact alphas it would bound the colour error in
//    every channel, and the interpolated alphas of the lightest samples add a second-order error that
//    tests/field/test_sampler.cpp and `mneu bench render` measure.
#include <cstdint>
#include <vector>

#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/sampling.hpp>

namespace mneu {

class SurfaceBound;
struct RenderOptions;

struct ShadingOptions {
  bool prune = false;
  const SurfaceBound* bound = nullptr;  // provably empty samples (prune only; ignored with a warp)
  float termination = 0.f;              // stop a ray once its transmittance is below this (prune only)
  float refine_budget = 0.f;            // per ray, weight left without network evaluation (prune; without colours, > 0 only)
  float refine_min_weight = 0.f;        // evaluate every sample at least this heavy (prune, no colours)
  bool colours = true;                  // false: no colour network at all (the frozen cache keeps samples)
};

struct ShadedChunk {
  Eigen::Index R = 0, S = 0, St = 0;  // rays, inner columns, all columns
  Tensorf rays;                        // R x 6
  Tensorf alpha, weight, zmid;         // R x St, valid up to end[r]
  std::vector<int> end;                // per ray: columns resolved (St unless terminated)
  Tensorf transmittance;               // R x 1: left after the last resolved column
  // Per column (row r * St + k): 1 network sample evaluated, 2 background sample evaluated, 4 alpha
  // from the placement's SDF values (no network), 5 provably empty; 0 past the end.
  std::vector<std::uint8_t> state;
  std::vector<std::uint8_t> network;   // 1 where the column's value comes from the NeuS networks
  std::vector<std::uint8_t> inside;    // R x S: |x| < 1 at the inner sample
  std::vector<std::uint8_t> coloured;  // per column: colour holds its colour
  Tensorf colour;                      // R*St x 3
  // Inner samples (row r * S + k): where the networks are evaluated at them.
  Tensorf points, dirs, gradient, feature;  // gradient in the ray's space (posed space with a warp)
  std::int64_t sdf_evaluations = 0, colour_evaluations = 0, background_evaluations = 0;
  std::int64_t placement_evaluations = 0;  // SDF-only values at placed samples the interpolation needed
};

ShadedChunk shade(const NeusModel& model, const Tensorf& rays, const RaySamples& rs, const RenderOptions& opt,
                  const ShadingOptions& so);

}  // namespace mneu
