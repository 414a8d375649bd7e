#pragma once
// optim/colour_edit.hpp: propagating painted vertex colours into the colour network (paper Sec. 3.4).
//
// Only the colour network trains (SDF, variance and background frozen). The supervision is the set of
// visible (vertex, camera) pairs of colour extraction (normal, frustum and depth tests) over the given
// cameras plus `aug_cameras` random cameras outside the object facing the edited region (camera
// augmentation); each step draws `batch` pairs of which at least `edited_fraction` belong to painted
// vertices (vertex augmentation), renders them with the tape and minimises
//   loss_weight * mean((rendered colour - target vertex colour)^2).
// The density is frozen, so sample positions do not change between steps; this first version re-places
// samples each step rather than caching them (the frozen-density cache of DESIGN.md is still to come).
#include <cstdint>
#include <vector>

#include "field/camera.hpp"
#include "field/model.hpp"
#include "field/render.hpp"
#include "mesh/mesh.hpp"

namespace mneu::optim {

struct ColourEditOptions {
  int iters = 300;
  int batch = 512;
  double lr = 1e-3;
  float loss_weight = 0.2f;
  float eps = 0.2f;              // depth-test tolerance
  int aug_cameras = 30;
  float edited_fraction = 0.25f;
  RenderOptions render;
  std::uint64_t seed = 0;
};

struct ColourEditReport {
  double painted_error_before = 0, painted_error_after = 0;      // mean |colour - target| over painted vertices seen
  double unpainted_error_before = 0, unpainted_error_after = 0;  // the same over unpainted ones
  std::int64_t pairs = 0, painted_pairs = 0;
};

// target: the edited mesh with colours (display RGB in [0,1]); painted: one flag per target vertex.
ColourEditReport colour_edit(NeusModel& model, const Mesh& target, const std::vector<std::uint8_t>& painted,
                             const std::vector<Camera>& cameras, const ColourEditOptions& opt);

}  // namespace mneu::optim
