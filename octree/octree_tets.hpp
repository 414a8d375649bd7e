#pragma once
// octree/octree_tets.hpp: a conforming tetrahedral grid on the leaves of a 2:1-balanced octree, for
// marching tets without cracks at level changes (DESIGN.md "Octree without cracks", paper Sec. 3.4).
//
// Nodes: every leaf corner, plus the centre of every "transition" leaf (one whose face or edge touches
// a finer leaf). Leaves with no finer neighbour across a face or an edge are cut into the 6 Kuhn tets
// of grid.hpp (no centre node); transition leaves are cut into pyramids from their centre over their
// six faces, each face triangulated with the edge-midpoint and face-centre nodes that finer neighbours
// add, each pyramid into tets with apex at the centre. Why that conforms: octree_tets.cpp, top.
//
// Node order: leaf by leaf in Morton order; each node is listed once, by the leaf that contains the
// voxel whose lowest corner it is. Node positions are in the caller's space (the octree's root cube),
// rounded to float from exact integer lattice coordinates (half-voxel units). All tets are positively
// oriented: det(p1 - p0, p2 - p0, p3 - p0) > 0 exactly on the lattice, and on the float positions as
// long as half a voxel spans many float ulps of the coordinates (a root near the origin: any L <= 16).
// No tet is degenerate. Deterministic, independent of the thread count.
// Sizes: about 1 node and 6 tets per full-depth leaf (16 bytes of indices per tet); transition leaves
// have 12 to 48 tets.
#include <cstdint>
#include <vector>

#include <mneu/mesh/grid.hpp>
#include <mneu/octree/octree.hpp>

namespace mneu {

// Returns the TetMesh: nodes #nodes x 3, tets #tets x 4. stats (optional): the octree's stats with
// nodes and tets filled in. tet_leaf (optional): #tets leaf indices, the leaf each tet lies in.
// Throws Error when nodes or tets exceed int32 indices.
TetMesh octree_tets(const Octree& octree, OctreeStats* stats = nullptr, std::vector<int32_t>* tet_leaf = nullptr);

// The stats octree_tets would fill, counted without building nodes or tets (24 bytes per leaf): for
// sizing a tree against a node budget.
OctreeStats octree_tet_counts(const Octree& octree);

}  // namespace mneu
