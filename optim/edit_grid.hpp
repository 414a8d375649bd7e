#pragma once
// optim/edit_grid.hpp: the octree grid an edit optimises on (paper Sec. 3.4, "Octree-based
// Optimization"), and dense colour-supervision vertices on it.
//
// Refinement is driven by dense area-uniform samples of the surfaces (mesh/sample.hpp), not by the mesh
// vertices: samples at a density tied to the finest cell size of their depth (samples_per_cell per h^2),
// so the K rule reaches that depth along the whole surface whatever the mesh resolution (res-64 and
// res-128 meshes of the built-in scene: 1.69 M and 1.72 M nodes at depth 9; README). What is sampled:
//  - the edited region: the faces of the source and the target with a vertex within region_margin of a
//    changed vertex (moved, added or painted target vertices, moved or removed source vertices:
//    mesh/edit_match.hpp), refined to the full depth L;
//  - the rest: the source's other faces only (the target's unchanged part lies on them, so the unchanged
//    surface is sampled once), refined to rest_depth: L if the tree fits max_nodes, else the deepest
//    depth that fits (the edited region keeps depth L even when it alone exceeds the budget:
//    over_budget says so).
// The octree is then balanced 2:1 and cut into conforming tets (octree/octree_tets.hpp). Deterministic
// for a seed, independent of the thread count.
#include <array>
#include <cstdint>
#include <vector>

#include <mneu/field/model.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/octree/octree.hpp>

namespace mneu::optim {

struct EditGridOptions {
  int octree_k = 8;              // K: a cell holding >= K samples (of the depths that may refine it) splits
  int band = 1;                  // rings of same-level cells around the surface at each depth (octree.hpp)
  // Samples per h_d^2 of surface area (h_d the cell size at the samples' depth d): a flat surface through
  // a level-(d-1) cell (area ~ 4 h_d^2) then holds ~16 samples, twice K = 8, so the K rule splits it.
  float samples_per_cell = 4.f;
  // Node budget of the tree (0: none). A geometry step on the reference network costs about 0.4 s +
  // 11 us per node on 2 cores (README, "The octree"): 1 M nodes is ~11 s a step, ~18 min for 100 steps
  // of depth 9, in under 1 GB; the whole surface of the built-in scene at depth 9 (1.76 M nodes) would
  // be ~19 s a step. The edited region keeps depth L whatever the budget.
  std::int64_t max_nodes = 1'000'000;
  float region_margin = -1.f;    // NeuS units; < 0: 2 mean edge lengths of the meshes + 2 cells of depth L
  float root_size = 2.f;         // the root cube: side root_size (NeuS units) ...
  Eigen::Vector3f root_centre = Eigen::Vector3f::Zero();  // ... centred here (NeuS space): [-1, 1]^3
  std::int64_t max_samples = std::int64_t(1) << 26;  // Error beyond (about 1.6 GB of samples and codes)
  std::uint64_t seed = 0;
};

struct EditGrid {
  TetMesh tm;
  std::vector<std::int8_t> tet_level;  // #tets: the level of the leaf each tet lies in
  OctreeStats stats;             // leaves per level, nodes, tets
  int depth = 0;                 // L, the edited region's depth
  float cell = 0;                // side of a cell of depth L, NeuS units
  int rest_depth = 0;            // the depth the rest of the surface is refined to (<= depth)
  bool over_budget = false;      // the tree has more than max_nodes nodes even at the lowest rest depth
  std::int64_t region_samples = 0, rest_samples = 0;
  float region_margin = 0;       // the margin used (NeuS units)
  std::vector<std::int64_t> tried_nodes;  // nodes of each rest depth tried, from `depth` down
};

// The changed vertices of an edit (diff from classify_edit(source, target)): moved, added and painted
// target vertices and moved and removed source vertices, #changed x 3.
Tensor<float> changed_points(const Mesh& source, const Mesh& target, const EditDiff& diff);

// The grid of an edit at depth L (1..16) refining first the surface near `changed` (#C x 3, may be
// empty: then the whole source surface is the rest). source and target valid with faces, every face
// inside the root cube (Error naming the mesh and the vertex otherwise); source may be empty (no
// vertices): then the target's whole surface is the rest.
EditGrid edit_grid(const Mesh& source, const Mesh& target, const Tensor<float>& changed, int depth,
                   const EditGridOptions& opt = {});
// The same with the changed points of classify_edit(source, target) (none when source is empty).
EditGrid edit_grid(const Mesh& source, const Mesh& target, int depth, const EditGridOptions& opt = {});

// ---- dense colour supervision ----
// A colour edit supervises vertex colours; on a coarse target mesh a fine painted pattern has too few
// vertices to carry it (paper Sec. 3.4: fine colour edits need dense vertices). These are the vertices of
// the model's own surface extracted on the edit grid of `depth` (the colour targets refined to full
// depth), near the colour targets, with target colours transferred from the target mesh.
struct DenseColourVertices {
  // The extracted surface's faces whose three vertices lie within the grid's region margin of a colour
  // target vertex: V, F, and C (RGBA) transferred from the target (transfer_targets).
  Mesh mesh;
  // Per vertex of mesh: the colour-target flag transferred from the target (transfer_targets): non-zero
  // where its colour is a target, else 0 (held like the rest of the surface).
  std::vector<std::uint8_t> painted;
  std::int64_t grid_nodes = 0;
  int rest_depth = 0;
};

// The colour step's one rule for vertices of the field's own surface that take their targets from the
// target mesh (the edited field's mesh after a geometry stage, the dense colour vertices): each point of
// V takes the RGBA colour of the closest point of the target's surface (mesh/closest_point.hpp),
// interpolated barycentrically and clamped to [0, 1], and the flag of that face's corner nearest to it
// (largest barycentric coordinate), or 0 where that closest point is farther than max_distance (the
// field's surface left the target there).
struct TransferredTargets {
  Tensor<float> colours;             // #V x 4
  std::vector<std::uint8_t> flags;   // #V
};
TransferredTargets transfer_targets(const Mesh& target, const std::vector<std::uint8_t>& target_flags,
                                    const Tensor<float>& V, float max_distance);

// model: the field whose surface carries the colours (after the geometry step, the edited one); target:
// the painted mesh (with colours; Error otherwise); colour_targets: #target V flags (painted, or painted
// and added vertices). No flagged vertex gives an empty result.
DenseColourVertices dense_colour_vertices(const NeusModel& model, const Mesh& source, const Mesh& target,
                                          const std::vector<std::uint8_t>& colour_targets, int depth,
                                          const EditGridOptions& opt = {});

// The colour step's supervision: the target mesh and its flags with the dense vertices appended (faces
// re-indexed; the dense faces are a separate piece, so vertex normals stay each surface's own). The
// target's per-vertex scalars are dropped (the dense vertices have none).
void append_dense_vertices(Mesh& target, std::vector<std::uint8_t>& painted, const DenseColourVertices& dense);

}  // namespace mneu::optim
