#pragma once
// mesh/colour_extraction.hpp: vertex colours by volume rendering (paper Sec. 3.3, "Differentiable Color
// Extraction").
//
// For vertex p and camera centre o, with d = (p - o) / |p - o|:
//   normal test  n . d < 0 (n the vertex normal),
//   frustum test p projects inside the camera's image,
//   depth test   |depth(o -> p) - |p - o|| <= eps (eps 0.2 in NeuS space), depth rendered by the field.
// The colour of a visible vertex is the NeuS rendered colour of the ray o -> p, averaged over the cameras
// that pass all tests. Vertices no camera sees get the fallback colour (neutral grey 0.5) and views = 0.
#include <vector>

#include "field/camera.hpp"
#include "field/model.hpp"
#include "field/render.hpp"

namespace mneu {

struct ColourExtractionOptions {
  float eps = 0.2f;                     // depth-test tolerance, NeuS units
  float fallback = 0.5f;                // grey for vertices no camera sees
  RenderOptions render;                 // the renderer's settings (perturb stays off)
};

struct ColourExtraction {
  Tensorf C;                 // #V x 4 RGBA in [0,1], alpha 1
  std::vector<float> views;  // #V: number of cameras that saw each vertex
};

// The (vertex, camera) pairs that pass all three tests: ray o -> p per pair (N x 6) and its vertex.
struct VisiblePairs {
  Tensorf rays;                     // #pairs x 6 (origin, unit direction)
  std::vector<Eigen::Index> vertex; // #pairs
  Tensorf rgb;                      // #pairs x 3: the rendered colour of each ray
};
VisiblePairs visible_pairs(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                           const std::vector<Camera>& cameras, const ColourExtractionOptions& opt = {});

// V, N: #V x 3 positions and normals (NeuS space; N need not be unit).
ColourExtraction colour_extraction(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                                   const std::vector<Camera>& cameras, const ColourExtractionOptions& opt = {});

}  // namespace mneu
