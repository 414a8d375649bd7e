#pragma once
// mesh/grid.hpp: the tetrahedral grids that marching tets runs on (paper Sec. 3.2).
//
// Two kinds, one contract (a node has a position and an sdf value; tets are 4 node indices):
//  - RegularGrid: n^3 nodes over the box [bmin, bmax] (NeuS space). Its tets are never stored: each cube
//    is cut the same way (the Kuhn split below) and its tets are generated on the fly, so a 256^3 grid
//    costs nothing beyond its value array (~100M tets would otherwise be 1.6 GB of indices).
//  - TetMesh: explicit node positions and tets, for the adaptive octree grid.
//
// The split. Every cube is cut into the 6 tets of the Kuhn (Freudenthal) triangulation: the tets along the
// main diagonal from corner (0,0,0) to (1,1,1), one per order in which the path 0 -> e_a -> e_a+e_b ->
// (1,1,1) raises the three axes. The paper cuts cubes into 5 tets; that needs mirrored cubes in a
// checkerboard to conform across faces. Kuhn needs no parity: every cube is a translate of one pattern,
// each cube face is cut along the diagonal that both neighbours agree on, and every edge of the grid
// joins a node to node + (dx,dy,dz) with dx,dy,dz in {0,1} not all 0. So an edge is named by its lower
// node and one of 7 directions (edge key = node*7 + dir-1): deduplicating vertices needs no hash table.
// The price is 20% more tets per cube and a slight bias along the (1,1,1) diagonal, which does not
// change convergence (vertex error is O(h^2) either way).
#include <cstdint>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>

namespace mneu {

// A cube corner is c = 4*dx + 2*dy + dz (x is the slowest axis, like the node index).
// kKuhnTets[t] lists the 4 corners of tet t, ordered so that det(p1-p0, p2-p0, p3-p0) > 0: marching tets
// orients its triangles from that order.
inline constexpr int kKuhnTets[6][4] = {
    {0, 4, 6, 7}, {0, 5, 4, 7}, {0, 6, 2, 7}, {0, 2, 3, 7}, {0, 1, 5, 7}, {0, 3, 1, 7}};

struct RegularGrid {
  int n = 0;                                                    // nodes per axis (>= 2)
  Eigen::Vector3f bmin = Eigen::Vector3f::Constant(-1.f);       // box corners, NeuS space
  Eigen::Vector3f bmax = Eigen::Vector3f::Constant(1.f);

  // Node index = (i*n + j)*n + k for x = i, y = j, z = k.
  int64_t num_nodes() const { return int64_t(n) * n * n; }
  // Position of node idx: bmin + (bmax - bmin) * (i / (n-1)) per axis, in float.
  Eigen::Vector3f node(int64_t idx) const;
  // Offset (in node index) of cube corner c = 4dx+2dy+dz from the cube's lowest corner.
  int64_t corner_offset(int c) const {
    return ((c >> 2) & 1) * int64_t(n) * n + ((c >> 1) & 1) * int64_t(n) + (c & 1);
  }
};

// An explicit tet grid. nodes #nodes x 3 (NeuS space); tets #tets x 4 indices into nodes, any
// orientation (marching tets reads it from the positions).
struct TetMesh {
  Tensor<float> nodes;
  Eigen::Matrix<int32_t, Eigen::Dynamic, 4, Eigen::RowMajor> tets;
};

// A grid of n nodes per axis over [bmin, bmax]. Throws Error unless n >= 2, n^3 fits in int64 edge keys
// (n <= 1<<20), and bmin < bmax on every axis with finite corners.
RegularGrid make_grid(int n, const Eigen::Vector3f& bmin, const Eigen::Vector3f& bmax);

// Writes the positions of nodes [begin, end) to xyz_out ((end-begin) x 3 floats, row-major), for chunked
// sdf evaluation. Throws Error unless 0 <= begin <= end <= num_nodes.
void grid_positions(const RegularGrid& g, int64_t begin, int64_t end, float* xyz_out);

// Checks what marching tets relies on (make_grid's conditions); throws Error naming the field.
void validate_grid(const RegularGrid& g);

// The regular grid as an explicit TetMesh: nodes in index order, tets cube by cube (cube (i,j,k) in index
// order, then kKuhnTets order). For tests and small grids only: 6 (n-1)^3 tets. Throws Error when
// n^3 does not fit in int32.
TetMesh to_tet_mesh(const RegularGrid& g);

}  // namespace mneu
