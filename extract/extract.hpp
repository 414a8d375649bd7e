#pragma once
// extract/extract.hpp: the SDF network on a tetrahedral grid, and the way back (paper Sec. 3.2; DESIGN.md
// "the grid pipeline is sparse by construction").
//   1. evaluate_grid / evaluate_nodes: the SDF at every node, inference mode, fixed chunks, no tape.
//   2. marching_tets (marching_tets.hpp): topology and vertices, outside autodiff.
//   3. marching_tets_backward: dL/dV -> dL/d(node value), only on nodes of crossing edges.
//   4. backprop_nodes: dL/d(node value) -> the SDF network's parameters, by re-running the taped network
//      on those nodes alone in chunks. Peak memory: O(nodes) floats + one chunk of activations.
#include <cstdint>
#include <functional>
#include <vector>

#include <mneu/core/random.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

// SDF values at the N^3 nodes of g (node index (i*n + j)*n + k), in NeuS space.
std::vector<float> evaluate_grid(const NeusModel& model, const RegularGrid& g);
// The same values where they matter, evaluating far fewer nodes: the SDF is evaluated on a coarse grid
// (every `stride`-th node); a coarse cell is active when its corners' signs differ or some corner has
// |sdf| < band * (the cell's diagonal); fine nodes of active cells are evaluated, the others get the
// trilinear interpolation of their coarse cell (same sign: for an SDF with |grad| <= band no surface
// passes through an inactive cell). Marching tets on the result gives the mesh of evaluate_grid except
// for surface pieces thinner than a coarse cell that no coarse node sees. Sign-changing edges lie only
// in active cells, so the backward pass reads only evaluated nodes.
struct BandStats {
  std::int64_t coarse_nodes = 0, fine_evaluated = 0, total_nodes = 0, active_cells = 0, cells = 0;
};
std::vector<float> evaluate_grid_banded(const NeusModel& model, const RegularGrid& g, int stride = 4,
                                        float band = 1.5f, BandStats* stats = nullptr);

// The model's zero level set: marching tets on every node of the res^3 grid over [-1, 1]^3 (NeuS space),
// V and F only (no colours); the plain extraction tests and benchmarks start from.
Mesh grid_surface(const NeusModel& model, int res);

// SDF values at explicit nodes (#nodes x 3).
std::vector<float> evaluate_nodes(const NeusModel& model, const Tensorf& nodes);

// Accumulates d/dtheta sum_i grad_i * sdf(position(node_i)) into the SDF parameters' grad().
// `chunk` rows of activations are alive at a time.
void backprop_nodes(const NeusModel& model, const SparseNodeGrad& g,
                    const std::function<Eigen::Vector3f(std::int64_t)>& position, std::int64_t chunk = 8192);

// An unbiased estimate of g on `budget` of its nodes, for a cheaper backprop_nodes: node n is kept with
// probability p_n = min(1, c |g_n|), c such that the p_n sum to budget (the largest gradients are kept
// for certain, nodes with a zero gradient never), and carries g_n / p_n; so the expected parameter
// gradient is the exact one. Systematic sampling in node order from one uniform draw of rng: `budget`
// nodes (one more or fewer by rounding), each with its own p_n. g itself when it has no more than
// `budget` nonzero entries.
SparseNodeGrad sample_node_grad(const SparseNodeGrad& g, std::int64_t budget, Random& rng);

}  // namespace mneu
