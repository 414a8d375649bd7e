#pragma once
// extract/masked_colours.hpp: colour extraction through a real scene's cameras and masks.
//
// The cameras of a captured scene (field/dataset.hpp's CameraSet: a NeuS/IDR or NeRF-synthetic folder)
// are the origins the paper casts its rays from. Where a camera has a mask, a (vertex, camera) pair
// counts only if the vertex projects inside it (the pixels the object was photographed in, the only ones
// a masked NeuS scene was trained on), on top of colour extraction's normal, frustum and depth tests
// (extract/colour_extraction.hpp). Cameras without a mask add no test: the results are then those of
// the camera-list functions. With masks, opt.render.progress is called after each camera, with
// (cameras done, cameras), instead of per chunk of rays.
#include <vector>

#include <mneu/extract/colour_extraction.hpp>
#include <mneu/field/dataset.hpp>

namespace mneu {

// The visible pairs of colour extraction that pass the mask test, camera-major as visible_pairs orders
// them. V, N: #V x 3 positions and normals (NeuS space).
VisiblePairs visible_pairs(const NeusModel& model, const Tensorf& V, const Tensorf& N, const CameraSet& cameras,
                           const ColourExtractionOptions& opt = {});

// Vertex colours averaged over the pairs that pass every test, the mask test included; views counts them.
ColourExtraction colour_extraction(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                                   const CameraSet& cameras, const ColourExtractionOptions& opt = {});

// Per camera of the set, the vertices of V (#V x 3) that project inside its mask (every vertex for a
// camera without one): the pairs the mask test keeps.
std::vector<std::vector<Eigen::Index>> vertices_in_masks(const CameraSet& cameras, const Tensorf& V);

}  // namespace mneu
