#pragma once
// extract/colour_extraction.hpp: vertex colours by volume rendering (paper Sec. 3.3, "Differentiable Color
// Extraction").
//
// For vertex p and camera centre o, with d = (p - o) / |p - o|:
//   normal test  n . d < 0 (n the vertex normal),
//   frustum test p projects inside the camera's image,
//   depth test   |depth(o -> p) - |p - o|| <= eps (eps 0.2 in NeuS space), depth rendered by the field.
// The colour of a visible vertex is the NeuS rendered colour of the ray o -> p, averaged over the cameras
// that pass all tests. Vertices no camera sees get the fallback colour (neutral grey 0.5) and views = 0.
#include <cstdint>
#include <functional>
#include <vector>

#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/frozen_density.hpp>

namespace mneu {

struct ColourExtractionOptions {
  float eps = 0.2f;                     // depth-test tolerance, NeuS units
  // Fast sampler: a pair whose rendered depth is within this of the depth test's tolerance (either
  // side) is rendered again, and takes that render's depth and colour, so that a decision the fast
  // render's small depth differences could flip is (as good as) the exact renderer's (0: none).
  float recheck_margin = 0.1f;
  // How the re-check renders. false (the default): NeuS's own sample distances (grid_placement off),
  // every sample the bound does not prove empty evaluated by the networks (refine_budget 0), the ray
  // stopped at transmittance recheck_termination: the colour then misses only the weight of the
  // provably empty samples (alpha ~1e-5 each, NeuS's guard; at most 1.3e-3 on a ray) and of what lies
  // beyond the stop, the depth only the latter's (<= 1e-6 x the ray's far end). About 3x the exact
  // sampler's rate on a sharp reference-size field (600 against 200 pairs/s at one thread, the torch
  // checkpoint at inv_s 2000, tools/bench/README.md). true: the exact sampler, bit for bit.
  bool recheck_exact = false;
  float recheck_termination = 1e-6f;
  // Progress of that re-render, in pairs (done, total), reported after render.progress's pass ends:
  // its own count, as it runs at its own rate. Empty: none.
  std::function<void(std::int64_t done, std::int64_t total)> recheck_progress{};
  float fallback = 0.5f;                // grey for vertices no camera sees
  RenderOptions render;                 // the renderer's settings (perturb stays off)
};

struct ColourExtraction {
  Tensorf C;                 // #V x 4 RGBA in [0,1], alpha 1
  std::vector<float> views;  // #V: number of cameras that saw each vertex
  std::int64_t pairs = 0, rechecked = 0;  // visible pairs; candidates rendered again (recheck_margin)
};

// The (vertex, camera) pairs that pass all three tests: ray o -> p per pair (N x 6) and its vertex.
struct VisiblePairs {
  Tensorf rays;                     // #pairs x 6 (origin, unit direction)
  std::vector<Eigen::Index> vertex; // #pairs
  Tensorf rgb;                      // #pairs x 3: the rendered colour of each ray
  // The pairs that passed the normal and frustum tests (the depth test's candidates, camera-major), and
  // each kept pair's index among them.
  std::int64_t candidates = 0;
  std::vector<std::int64_t> candidate;
  std::int64_t rechecked = 0;  // candidates rendered again (recheck_margin)
};
VisiblePairs visible_pairs(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                           const std::vector<Camera>& cameras, const ColourExtractionOptions& opt = {});

// V, N: #V x 3 positions and normals (NeuS space; N need not be unit).
ColourExtraction colour_extraction(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                                   const std::vector<Camera>& cameras, const ColourExtractionOptions& opt = {});

// ---- differentiable colour extraction (paper Sec. 3.3) ----
// The colours of the visible pairs averaged per vertex, as a taped #V x 3 function (vertices no pair
// sees get the constant fallback). Two paths:
//  - vertex_colours_frozen: through the frozen-density cache fr = freeze_rays(model, vp.rays, ...)
//    (field/frozen_density.hpp). A function of the COLOUR NETWORK ONLY; cheap per step (only the colour
//    network runs, on the kept samples). Equals the full path within fr.dropped per pair. Colour
//    editing uses this one.
//  - vertex_colours_taped: through render_rays_train on vp.rays. A function of EVERY network: the colour
//    network and the SDF network (normals, features and weights; sample positions are placed without
//    the tape, as NeuS does) and the variance. Memory grows with #pairs x samples x width: for small
//    sets of pairs, or chunk them yourself.
ad::Var<float> vertex_colours_frozen(const NeusModel& model, const VisiblePairs& vp, const FrozenRays& fr,
                                     Eigen::Index n_vertices, float fallback = 0.5f);
ad::Var<float> vertex_colours_taped(const NeusModel& model, const VisiblePairs& vp, Eigen::Index n_vertices,
                                    const ColourExtractionOptions& opt = {});

}  // namespace mneu
