#pragma once
// mesh/marching_tets.hpp: differentiable marching tetrahedra (paper Sec. 3.2), forward and backward.
//
// Signs (paper eq. sign): with s_i = value_i - s, node i is outside when s_i > 0 and inside when s_i <= 0
// (so a node exactly at the threshold is inside). NeuS space: sdf < 0 inside, so s = 0 gives the surface.
// A tet edge (a, b) whose endpoints differ in sign carries one vertex (paper eq. vertex_position):
//     p = (v_a s_b - v_b s_a) / (s_b - s_a) = (1 - w) v_a + w v_b,   w = s_a / (s_a - s_b),
// shared by every tet around the edge. Triangles are counter-clockwise seen from outside: the normal
// (p1 - p0) x (p2 - p0) points towards increasing sdf.
//
// Topology (signs, crossing edges, the 16-case table) is discrete and lives outside autodiff; the result
// keeps, per vertex, its edge and weight, which is all the backward pass reads (libigl's BC, as data).
// Output order is deterministic and independent of the thread count: vertices are sorted by edge (a, b)
// with a < b, triangles follow the grid's cube order (regular grid) or the tet order (TetMesh), and within
// a tet the table order. The regular grid path and the TetMesh path agree exactly on to_tet_mesh(g).
//
// Degenerate inputs, and what happens to them (nothing is dropped silently):
//  - w is clamped to [kWeightClamp, 1 - kWeightClamp], so vertices of different edges at one node never
//    coincide and no triangle has zero area (see kWeightClamp). Equal values on an edge are no crossing.
//  - a non-finite value or position on a crossing edge throws Error("marching_tets", "node i", ...);
//    a non-finite value with no crossing edge (NaN counts as inside) yields no geometry and no error;
//  - a surface that reaches the grid's boundary stays open there (topology_report shows it);
//  - TetMesh: a tet index outside [0, #nodes) throws; a zero-volume tet with a crossing throws;
//  - more than INT32_MAX vertices throws (F is int32).
// Memory: the value array (the caller's) plus O(output); no per-node arrays are allocated.
#include <cstdint>
#include <type_traits>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>
#include <mneu/mesh/grid.hpp>

namespace mneu {

// Clamp on the interpolation weight w. Two vertices on different edges at node a lie at least
// ~ 0.57 * kWeightClamp * h apart (0.57 = sin of the smallest angle, 35 deg, between two Kuhn edges at a
// node; h the cube size). For them to stay distinct (and their triangles non-degenerate) after rounding
// to float, that distance must exceed a few ulp of the coordinates: 0.57 * c * h > 4 * 2^-23 * |x|_max,
// i.e. c > 8.4e-7 * |x|_max / h. Over the NeuS box [-1,1]^3, |x|_max / h = (N-1)/2, so 1e-4 would be
// safe only up to N ~ 240; 1e-3 is safe up to N ~ 2400 (octree depth 11). The price is a vertex moved by
// at most 1e-3 of its edge where a node sits (almost) exactly on the threshold, far below the O(h^2)
// interpolation error of a smooth surface.
inline constexpr double kWeightClamp = 1e-3;

template <class S>
struct MarchingTetsResultT {
  Tensor<S> V;                                                  // #V x 3 vertex positions
  Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor> F;  // #F x 3, CCW from outside (= FaceMat)
  Eigen::Matrix<int64_t, Eigen::Dynamic, 2, Eigen::RowMajor> edge;  // #V x 2 node indices (a, b), a < b
  Eigen::Matrix<S, Eigen::Dynamic, 1> w;  // #V: V = (1 - w) v_a + w v_b, w = s_a / (s_a - s_b), clamped
};
using MarchingTetsResult = MarchingTetsResultT<float>;

// values: g.num_nodes() (or tm.nodes.rows()) sdf values in node order; s: the threshold. S = float for
// work, double for gradient checks (node positions are the float positions, widened).
template <class S>
MarchingTetsResultT<S> marching_tets(const RegularGrid& g, const S* values, std::type_identity_t<S> s = S(0));
template <class S>
MarchingTetsResultT<S> marching_tets(const TetMesh& tm, const S* values, std::type_identity_t<S> s = S(0));

// dL/d(node values), sparse: exactly the nodes of r.edge, unique and ascending, each with its gradient
// (zero when dL/dV happens to be zero there). Every other node's gradient is zero.
template <class S>
struct SparseNodeGradT {
  std::vector<int64_t> node;
  std::vector<S> grad;
};
using SparseNodeGrad = SparseNodeGradT<float>;

// Backward of marching_tets: r is the result of marching_tets(g or tm, values, s) with the same arguments;
// dL_dV is #V x 3. The gradient of the clamped weight is taken as that of the unclamped eq.
// vertex_position (straight-through at the clamp), so that a node sitting exactly on the threshold still
// receives a gradient; elsewhere it is the exact derivative (equations in marching_tets.cpp).
// Throws Error when dL_dV is not #V x 3. Sums per node are accumulated in double, in vertex order.
template <class S>
SparseNodeGradT<S> marching_tets_backward(const RegularGrid& g, const S* values, std::type_identity_t<S> s,
                                          const MarchingTetsResultT<S>& r, const Tensor<S>& dL_dV);
template <class S>
SparseNodeGradT<S> marching_tets_backward(const TetMesh& tm, const S* values, std::type_identity_t<S> s,
                                          const MarchingTetsResultT<S>& r, const Tensor<S>& dL_dV);

}  // namespace mneu
