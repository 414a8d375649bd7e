#pragma once
// octree/octree.hpp: the adaptive octree of the paper (Sec. 3.4, "Octree-based Optimization").
//
// A root cube S_0 covers the given points (mesh vertices, or dense surface samples: optim/edit_grid.hpp);
// a cell with at least K points splits into eight, up to depth L (root depth 0). Points are counted with
// multiplicity. Each point set may carry its own depth d <= L (graded refinement: an edited region to
// full depth, the rest of the surface coarser): its points count for the K rule only in cells of level
// < d, so they refine down to level d and no further. Two refinements follow, both for extraction:
//  - surface band (DMTet's advice, DESIGN.md): after the K rule, every level-d cell within `band` rings
//    of 26-neighbours of a level-d seed becomes a leaf of level >= d too, so that level changes stay off
//    the surface. The seeds of a depth d are the level-d cells holding points of depth d whose parent
//    holds >= K points of depth >= d (the level-d leaves of the K-rule tree that hold points, when every
//    set has depth L). Seeds are taken from the K-rule tree once (no flooding).
//  - 2:1 balance across faces and edges: two leaves sharing a face or an edge segment differ by at most
//    one level. Vertex-only neighbours are not balanced: octree_tets needs only that every node on a
//    leaf's face is its corner, an edge midpoint or the face centre, which face+edge balance gives.
// Both refinements split only cells they must split, so the tree is the coarsest one with these
// properties that refines the K-rule tree (tests compare it with a brute-force reference).
//
// Integer coordinates: a cell at level l is (l, x, y, z) with x, y, z in [0, 2^l), covering
// root_min + root_size * [x, x+1) / 2^l (likewise y, z). "Voxels" are the cells at level L.
// Build: points are Morton-coded at depth L and sorted once; the tree splits sorted ranges
// (O(n log n), no per-cell copies). Output is deterministic and independent of the thread count.
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>

namespace mneu {

inline constexpr int kOctreeMaxDepth = 16;

struct OctreeOptions {
  int max_depth = 9;      // L in [0, kOctreeMaxDepth]; the paper uses 7, 8, 9
  int min_points = 8;     // K >= 1: a cell holding at least K points splits
  int band = 1;           // surface band width in finest cells (>= 0); 0 keeps the K-rule tree
  float padding = 0.05f;  // root side = (1 + 2 padding) * largest extent of the points' box, >= 0
};

// A point set and the depth down to which it refines (-1: the tree's max_depth; 0: it only has to lie in
// the root).
struct OctreePoints {
  const Tensor<float>* points = nullptr;
  int depth = -1;
};

struct OctreeCell {
  int32_t level = 0, x = 0, y = 0, z = 0;
};

struct OctreeStats {
  int depth = 0;                                            // deepest leaf level
  int64_t leaves = 0;
  std::array<int64_t, kOctreeMaxDepth + 1> leaves_at_depth{};
  int64_t nodes = 0;  // tet grid nodes (sdf evaluations): filled by octree_tets, 0 from Octree::stats
  int64_t tets = 0;   // filled by octree_tets
};

class Octree {
 public:
  // point_sets: each #P_i x 3 (caller's space, e.g. NeuS); sets may be empty but not all of them. The root
  // cube is centred on the points' bounding box with side (1 + 2 padding) * its largest extent (1 when
  // all points coincide). Throws Error on bad options, a set that is not #P x 3, non-finite points, or no
  // points at all.
  static Octree build(const std::vector<const Tensor<float>*>& point_sets, const OctreeOptions& opt = {});
  // The same in a given root cube [root_min, root_min + root_size]^3 (e.g. the NeuS box); opt.padding is
  // unused. Points outside the closed cube throw Error; no points gives the root as the one leaf.
  static Octree build(const std::vector<const Tensor<float>*>& point_sets, const OctreeOptions& opt,
                      const Eigen::Vector3d& root_min, double root_size);
  // Graded: each set refines down to its own depth (in [0, opt.max_depth], or -1 for max_depth; Error
  // otherwise). With every depth -1 this is the build above.
  static Octree build_graded(const std::vector<OctreePoints>& point_sets, const OctreeOptions& opt,
                             const Eigen::Vector3d& root_min, double root_size);

  int max_depth() const { return L_; }
  const Eigen::Vector3d& root_min() const { return root_min_; }
  double root_size() const { return root_size_; }
  double cell_size(int level) const { return root_size_ / double(int64_t(1) << level); }

  // #leaves cells, in Morton order (depth-first, child c = 4 dx + 2 dy + dz as grid.hpp's corners).
  const std::vector<OctreeCell>& leaves() const { return leaves_; }
  // Index of the leaf containing voxel (x, y, z) in [0, 2^L)^3 (Error outside). `near`: any leaf index
  // as a hint, or -1; the search climbs to the common ancestor, so a nearby hint costs O(1) on average.
  int32_t leaf_containing(int32_t x, int32_t y, int32_t z, int32_t near = -1) const;
  // Whether cell c is split (an inner node of the tree). False for a leaf, for a cell inside a coarser
  // leaf and for a cell outside the root.
  bool is_split(const OctreeCell& c, int32_t near = -1) const;
  OctreeStats stats() const;

 private:
  Octree() = default;
  int32_t walk(int32_t from, OctreeCell from_cell, const OctreeCell& target, OctreeCell* found) const;
  void split(int32_t node);
  struct Span;
  void grow(int32_t node, int level, uint64_t code0, const Span* spans, int n_spans, int K);
  void balance();
  void collect_leaves();

  int L_ = 0;
  Eigen::Vector3d root_min_ = Eigen::Vector3d::Zero();
  double root_size_ = 1;
  // Tree nodes; node 0 is the root. node_[i] >= 0: inner node, its 8 children are the consecutive nodes
  // from node_[i] (child c = 4 dx + 2 dy + dz); node_[i] < 0: a leaf, of index -node_[i] - 1 once
  // collect_leaves has numbered them. Children come in groups 1 + 8 g, so one parent per group.
  std::vector<int32_t> node_, group_parent_;
  std::vector<int32_t> node_of_leaf_;
  std::vector<OctreeCell> leaves_;
};

}  // namespace mneu
