#pragma once
// extract/highres.hpp: marching tetrahedra at high resolution (1024^3, 2048^3) in bounded memory, for the
// non-differentiable export.
//
// The fine grid g (n nodes per axis) is never stored. The algorithm:
//  1. a coarse grid, every `coarse_step`-th fine node per axis (and the last one), is evaluated: C^3 values;
//  2. a coarse cell is active when its corners' signs differ or some corner has |sdf - s| below
//     band * (the cell's diagonal): the rule of extract/extract.hpp's evaluate_grid_banded (same stride, same
//     band: same active cells). For an SDF with Lipschitz constant L <= 2 band, no surface passes through
//     an inactive cell (any point of a cell lies within half a diagonal of a corner), so skipping them
//     loses nothing; where the field is steeper than that, thin pieces no coarse node sees can be missed
//     (as with the banded evaluation);
//  3. the fine grid is walked in x-slabs one coarse cell thick. In a slab, the fine nodes of its active
//     cells are evaluated (each fine node at most once over the whole run: the slab's last node layer is
//     carried into the next slab), the fine cubes of active cells whose corners differ in sign are cut
//     into the grid's Kuhn tets (mesh/grid.hpp), and marching_tets(TetMesh) runs on them;
//  4. vertices are named by the global fine edge key (lower node * 7 + direction - 1, as the regular grid
//     path) and merged across slab faces, so there are no seams and no duplicated vertices; triangles
//     come out in global cube order.
// Where the band holds (every fine cube with a sign change lies in an active coarse cell), the result is
// identical, array for array (V, F, edge, w), to marching_tets(g, evaluate_grid(...)) on the full grid.
// Memory: C^3 coarse values, one slab of (coarse_step + 1) n^2 floats + bytes, and the output
// (O(surface)); never O(n^3).
#include <cstdint>
#include <functional>

#include <mneu/core/tensor.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>

namespace mneu {

struct HighresOptions {
  int coarse_step = 0;    // fine cells per coarse cell; 0: default_coarse_step(n)
  float band = 1.5f;      // active when some corner has |sdf - threshold| < band * cell diagonal
  float threshold = 0.f;  // the level set s (sdf > s is outside)
  // Called after each slab with (slabs done, slabs); for progress lines. Empty: none.
  std::function<void(std::int64_t done, std::int64_t total)> progress;
};

struct HighresStats {
  std::int64_t coarse_nodes = 0, cells = 0, active_cells = 0;
  std::int64_t fine_evaluated = 0;    // fine nodes evaluated in slabs (coarse nodes not counted)
  std::int64_t mixed_cubes = 0;       // fine cubes with a sign change
  std::int64_t peak_slab_nodes = 0;   // the most fine nodes evaluated in one slab
  int coarse_step = 0, slabs = 0;
};

// 4 for n <= 1024 (the banded evaluation's stride), 8 above (fewer coarse nodes at 2048).
int default_coarse_step(int n);

// Evaluates sdf at `pts` (#pts x 3, NeuS space) into out[0..#pts). Must give each point the same value
// whatever the batch (true of NeusModel::sdf_infer).
using SdfBatchFn = std::function<void(const Tensorf& pts, float* out)>;

MarchingTetsResult extract_highres(const SdfBatchFn& sdf, const RegularGrid& g, const HighresOptions& opt = {},
                                   HighresStats* stats = nullptr);
MarchingTetsResult extract_highres(const NeusModel& model, const RegularGrid& g, const HighresOptions& opt = {},
                                   HighresStats* stats = nullptr);

}  // namespace mneu
