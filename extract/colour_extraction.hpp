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
  // the ray stopped at transmittance recheck_termination, and the networks at every sample the bound
  // does not prove empty but the lightest, whose weight together stays within recheck_budget per ray
  // (their alphas from the SDF at their interval's ends, their colour their neighbour's: render.hpp);
  // 0: at every one. The depth then misses only the weight beyond the stop (<= 1e-6 x the ray's far
  // end) and the lightest samples' alpha error. On the demo's model and the sharp reference-size field
  // the depth test agrees with exact's as often as with 0 (tools/bench/README.md); the re-check of the
  // sharp field's res-128 extraction took 15 s instead of 19 (the build before, which also packed the
  // networks' weights at every call). true: the exact sampler, bit for bit.
  bool recheck_exact = false;
  float recheck_termination = 1e-6f;
  float recheck_budget = 1e-3f;
  // Progress of that re-render, in pairs (done, total), reported after render.progress's pass ends:
  // its own count, as it runs at its own rate. Empty: none.
  std::function<void(std::int64_t done, std::int64_t total)> recheck_progress{};
  float fallback = 0.5f;                // grey for vertices no camera sees
  // The renderer's settings (perturb stays off). The fast sampler's refine_budget is 1e-2 here, not the
  // renders' 1e-3: the pass colours the pairs and finds the depth test's borderline ones, whose depth the
  // re-check renders again; the samples it leaves without evaluation take their neighbours' colours.
  // On the sharp reference-size field that pass of the res-128 extraction took 105 s instead of 113 s,
  // its colours as close to exact's and its depth test agreeing as often (100 %); on the demo's model the
  // depth test agrees with exact's on 99.977 % of the pairs instead of 99.989 % (3 more of 26,445
  // pairs decided otherwise; tools/bench/README.md).
  RenderOptions render = [] {
    RenderOptions r;
    r.refine_budget = 1e-2f;
    return r;
  }();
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
