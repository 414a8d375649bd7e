#pragma once
// optim/colour_edit.hpp: propagating painted vertex colours into the colour network (paper Sec. 3.4).
//
// Only the colour network trains (SDF, variance and background frozen). The supervision is the set of
// visible (vertex, camera) pairs of colour extraction (normal, frustum and depth tests) over the given
// cameras plus `aug_cameras` random cameras outside the object facing the edited region (camera
// augmentation: on a sphere of radius aug_radius around the painted vertices' centre, at least
// aug_min_distance from the origin, i.e. outside the unit sphere that bounds the object). Each step draws
// `batch` pairs of which at least `edited_fraction` belong to painted vertices (vertex augmentation) and
// minimises, with loss = Pair (mneu's default),
//   loss_weight * mean over the pairs of (rendered colour - target colour)^2   (weight 0.2, Adam 1e-3)
// with target colour = the painted vertex colour on painted pairs, and on the others the source model's
// own render of that pair (keep_unpainted_renders; the paper uses the vertex colour there too); or, with
// loss = Vertex (the paper's L2 on vertex colours), draws vertices (at least edited_fraction of the
// batch's pairs from painted ones) and their supervising pairs, up to `batch` pairs, and minimises
//   loss_weight * mean over the vertices of (mean of its rendered pairs - target colour)^2
// with the target of an unpainted vertex its colour or (keep_unpainted_renders) the mean of the source
// model's renders of its pairs. painted flags: 0 unpainted, 1 painted, 2 painted new geometry (an added
// or reshaped part: reported apart as well).
// on the frozen-density fast path (field/frozen_density.hpp): the rays of all pairs are cached once
// (samples with weight < min_weight dropped) and only the colour network runs per step.
// The errors of the report are measured with the full renderer (render_rays), not the cache.
// One step at a time: optim/colour_editor.hpp.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu::optim {

enum class ColourLoss { Pair, Vertex };
const char* to_string(ColourLoss l);              // "pair", "vertex"
ColourLoss colour_loss(const std::string& name);  // the inverse; Error on anything else

struct ColourEditOptions {
  ColourLoss loss = ColourLoss::Pair;
  int iters = 1000;              // not given by the paper; chosen so that painted vertices converge (README)
  int batch = 1024;              // pairs per step
  double lr = 1e-3;              // paper: Adam, fixed 1e-3
  float loss_weight = 0.2f;      // paper
  float eps = 0.2f;              // depth-test tolerance
  int aug_cameras = 30;          // paper
  double aug_radius = 2.5;
  double aug_min_distance = 1.5;
  float edited_fraction = 0.25f;  // paper: at least a quarter
  float min_weight = 1e-4f;       // frozen-density pruning threshold
  // Per pair ray, the weight mass the frozen-density cache may leave without colour (its lightest
  // samples; field/frozen_density.hpp): the cached colour is within it of the render in every channel,
  // and each step evaluates the colour network at fewer samples (0: min_weight alone).
  float cache_budget = 1e-3f;
  // At most this many (vertex, camera) pairs are cached and drawn from (a kept sample costs about 1 kB,
  // its 256 features most of it: a pair of the fitted reference model kept 42 samples, 4.5 GB for 100k
  // pairs, and a young one with its weight spread along the ray more): beyond it a deterministic, evenly
  // strided subset is kept, painted pairs first (up to half of it). The errors of the report are still measured on every visible pair.
  std::int64_t max_pairs = 100000;
  // The target of an unpainted pair: true (mneu's default) = the colour the source model renders for that
  // very (vertex, camera) pair, so what was not painted keeps its view-dependent look; false (the paper's
  // loss) = the target mesh's vertex colour, a mean over views, which pulls every view towards the mean.
  bool keep_unpainted_renders = true;
  RenderOptions render;
  std::uint64_t seed = 0;
};

struct ColourEditProgress {
  int iter = 0, iters = 0;
  float loss = 0;
};

struct ColourEditReport {
  // Per vertex: |extracted colour - target| (extracted = mean over the supervising pairs, as colour
  // extraction does), averaged over channels and over painted / unpainted vertices that some pair sees.
  double painted_error_before = 0, painted_error_after = 0;
  double unpainted_error_before = 0, unpainted_error_after = 0;
  // The same per (vertex, camera) pair instead of per vertex.
  double painted_pair_error_before = 0, painted_pair_error_after = 0;
  // The same per vertex over the vertices of new geometry (flag 2) alone.
  double new_geometry_error_before = 0, new_geometry_error_after = 0;
  std::int64_t new_geometry_vertices_seen = 0;
  std::int64_t supervised_pairs = 0;  // pairs cached and trained on (<= max_pairs)
  std::int64_t pairs = 0, painted_pairs = 0, painted_vertices_seen = 0, cameras = 0;
  std::int64_t cached_samples = 0, total_samples = 0;  // frozen-density cache: kept / before pruning
  double max_dropped = 0;                             // largest dropped weight mass of a ray
  double seconds_cache = 0, seconds_per_iter = 0;
};

// target: the edited mesh with colours (display RGB in [0,1]); painted: one flag per target vertex.
// Throws Error (the model untouched) on a mesh without colours, a wrong painted size, no visible pair;
// and (the colour network then partly trained: do not save it) when the loss becomes NaN or Inf.
ColourEditReport colour_edit(NeusModel& model, const Mesh& target, const std::vector<std::uint8_t>& painted,
                             const std::vector<Camera>& cameras, const ColourEditOptions& opt,
                             const std::function<void(const ColourEditProgress&)>& progress = {});

// The camera augmentation alone: n cameras at `radius` from `centre` in random directions (seeded),
// pushed out to at least `min_distance` from the origin, each looking at `centre`.
std::vector<Camera> augmentation_cameras(const Eigen::Vector3d& centre, int n, double radius, double min_distance,
                                         int width, int height, std::uint64_t seed);

}  // namespace mneu::optim
