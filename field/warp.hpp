#pragma once
// field/warp.hpp: a map from the space the renderer samples in (the "posed" space) to the space the
// networks were trained in (the "source" space), for rendering a field by bending (object motion).
//
// field/ knows only this interface; extract/motion.hpp implements it from a source and a posed mesh. The
// renderer (field/render.hpp, RenderOptions::warp) maps every sample point x by the warp before the
// networks see it and uses the Jacobian J = dW/dx to bring the SDF gradient back into posed space
// (grad_posed = J^T grad_src) and to carry view directions into source space (J d, renormalised).
//
// A point can also be marked empty: no part of the source object maps there (the object moved away).
// For such a point the renderer does not query the networks; it uses the sdf and gradient the warp
// gives (a positive distance, the posed surface's own signed distance for extract/motion.hpp, so that the
// rendered field stays close to continuous across the border of the empty region) and no colour.
#include <cstdint>
#include <vector>

#include <mneu/core/tensor.hpp>

namespace mneu {

struct WarpedPoints {
  Tensorf points;                   // N x 3, W(x) in source space (x itself where empty)
  Tensorf jacobian;                 // N x 9, row-major dW/dx (J(i, 3a + b) = dW_a / dx_b); empty unless asked
  std::vector<std::uint8_t> empty;  // N flags: 1 = nothing of the object here
  Tensorf empty_sdf;                // N x 1, the sdf to use where empty (> 0), undefined elsewhere
  Tensorf empty_gradient;           // N x 3, its gradient in posed space; only with the Jacobian
};

class PointWarp {
 public:
  virtual ~PointWarp() = default;
  // points N x 3 in posed space. Must be deterministic and independent of the thread count; called
  // from inside the renderer's parallel chunks (so may run nested parallel work, or none).
  virtual void apply(const Tensorf& points, bool with_jacobian, WarpedPoints& out) const = 0;
};

}  // namespace mneu
