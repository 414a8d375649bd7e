// octree/octree.cpp: octree build (K rule, surface band) and 2:1 face+edge balance (paper Sec. 3.4).
#include <mneu/octree/octree.hpp>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <string>

#include <tbb/parallel_sort.h>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

namespace {

constexpr std::size_t kChunk = 8192;

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw Error("octree", where, what);
}

// Morton code of a voxel: bits of x, y, z interleaved, x the most significant of each triple, so that
// the child index at every level is 4 dx + 2 dy + dz and depth-first order is code order.
uint64_t spread3(uint64_t v) {
  v &= 0x1fffff;
  v = (v | v << 32) & 0x1f00000000ffffULL;
  v = (v | v << 16) & 0x1f0000ff0000ffULL;
  v = (v | v << 8) & 0x100f00f00f00f00fULL;
  v = (v | v << 4) & 0x10c30c30c30c30c3ULL;
  v = (v | v << 2) & 0x1249249249249249ULL;
  return v;
}
uint64_t compact3(uint64_t v) {
  v &= 0x1249249249249249ULL;
  v = (v ^ (v >> 2)) & 0x10c30c30c30c30c3ULL;
  v = (v ^ (v >> 4)) & 0x100f00f00f00f00fULL;
  v = (v ^ (v >> 8)) & 0x1f0000ff0000ffULL;
  v = (v ^ (v >> 16)) & 0x1f00000000ffffULL;
  v = (v ^ (v >> 32)) & 0x1fffffULL;
  return v;
}
uint64_t morton(uint64_t x, uint64_t y, uint64_t z) { return spread3(x) << 2 | spread3(y) << 1 | spread3(z); }

void sort_unique(std::vector<uint64_t>& v) {
  tbb::parallel_sort(v.begin(), v.end());  // a total order on integers: the result is unique
  v.erase(std::unique(v.begin(), v.end()), v.end());
}

// The voxels within Chebyshev distance `band` of a seed voxel (the band rings), sorted: one axis at a
// time, each pass (2 band + 1) times the set, instead of (2 band + 1)^3 at once.
std::vector<uint64_t> dilate(std::vector<uint64_t> set, int band, int L) {
  const int64_t n = int64_t(1) << L;
  for (int axis = 0; axis < 3; ++axis) {
    std::vector<uint64_t> out(set.size() * std::size_t(2 * band + 1), ~uint64_t(0));
    parallel_chunks(set.size(), kChunk, [&](std::size_t b, std::size_t e, std::size_t) {
      for (std::size_t i = b; i < e; ++i) {
        int64_t c[3] = {int64_t(compact3(set[i] >> 2)), int64_t(compact3(set[i] >> 1)), int64_t(compact3(set[i]))};
        const int64_t c0 = c[axis];
        for (int d = -band; d <= band; ++d) {
          c[axis] = c0 + d;
          if (c[axis] >= 0 && c[axis] < n)
            out[i * std::size_t(2 * band + 1) + std::size_t(d + band)] = morton(c[0], c[1], c[2]);
        }
      }
    });
    sort_unique(out);
    if (!out.empty() && out.back() == ~uint64_t(0)) out.pop_back();
    set = std::move(out);
  }
  return set;
}


struct DepthGroup {
  std::vector<uint64_t> points, band;  // voxel codes (level L), sorted; band: first voxels of band cells
};

// Appends the voxel codes (level L) of the rows of P; points within 1e-9 of the root size outside the
// cube count as on its boundary (the automatic root has no padding when padding = 0, and its corner is
// rounded). Error names the set and row of a point outside the closed cube or non-finite.
void append_codes(const Tensor<float>* P_, std::size_t s, const Eigen::Vector3d& root_min, double root_size, int L,
                  std::vector<uint64_t>& codes) {
  if (!P_) fail("point set " + std::to_string(s), "null pointer");
  const Tensor<float>& P = *P_;
  if (P.rows() > 0 && P.cols() != 3)
    fail("point set " + std::to_string(s), "#P x " + std::to_string(P.cols()) + ", expected #P x 3");
  const int64_t n = int64_t(1) << L;
  const double scale = double(n) / root_size, tol = 1e-9 * root_size, top = root_size + tol;
  const std::size_t base = codes.size();
  codes.resize(base + std::size_t(P.rows()));
  std::vector<int64_t> bad(num_chunks(std::size_t(P.rows()), kChunk), -1);
  parallel_chunks(std::size_t(P.rows()), kChunk, [&](std::size_t b, std::size_t e, std::size_t c) {
    for (std::size_t r = b; r < e; ++r) {
      uint64_t q[3];
      for (int a = 0; a < 3; ++a) {
        const double t = double(P(int64_t(r), a)) - root_min[a];
        if (!(t >= -tol && t <= top)) {  // also catches NaN
          if (bad[c] < 0) bad[c] = int64_t(r);
          q[a] = 0;
          continue;
        }
        q[a] = uint64_t(std::clamp<int64_t>(int64_t(std::floor(t * scale)), 0, n - 1));
      }
      codes[base + r] = morton(q[0], q[1], q[2]);
    }
  });
  for (int64_t r : bad)
    if (r >= 0)
      fail("point set " + std::to_string(s) + ", row " + std::to_string(r), "point outside the root cube (or non-finite)");
}

// Band seeds of depth d (codes of level-d cells, sorted, unique): the cells holding points of depth d
// whose parent holds >= K points of depth >= d, i.e. the level-d leaves of the K-rule tree holding them.
std::vector<uint64_t> seed_cells(const std::vector<DepthGroup>& groups, int d, int L, int K) {
  const std::vector<uint64_t>& pts = groups[std::size_t(d)].points;
  const int up = 3 * (L - d + 1), cell = 3 * (L - d);
  std::vector<uint64_t> seeds;
  for (std::size_t i = 0; i < pts.size();) {
    const uint64_t parent = pts[i] >> up;
    std::size_t j = i;
    while (j < pts.size() && (pts[j] >> up) == parent) ++j;
    int64_t count = 0;
    for (int e = d; e <= L; ++e) {
      const std::vector<uint64_t>& g = groups[std::size_t(e)].points;
      count += std::lower_bound(g.begin(), g.end(), (parent + 1) << up) - std::lower_bound(g.begin(), g.end(), parent << up);
    }
    if (count >= K)
      for (std::size_t q = i; q < j; ++q)
        if (seeds.empty() || seeds.back() != pts[q] >> cell) seeds.push_back(pts[q] >> cell);
    i = j;
  }
  return seeds;
}

}  // namespace

void Octree::split(int32_t node) {
  if (node_.size() + 8 > std::size_t(std::numeric_limits<int32_t>::max()))
    fail("tree", "more than 2^31 tree nodes");
  node_[std::size_t(node)] = int32_t(node_.size());
  node_.insert(node_.end(), 8, -1);
  group_parent_.push_back(node);
}

// Point and band codes of one depth group, restricted to a cell (sorted ranges).
struct Octree::Span {
  const uint64_t *p0, *p1, *r0, *r1;
  int depth;
};

// K rule and band: a cell at `level` whose voxel codes start at code0 splits when it holds >= K points of
// the groups deeper than `level` or a band cell of such a group. `spans` lists those groups only.
void Octree::grow(int32_t node, int level, uint64_t code0, const Span* spans, int n_spans, int K) {
  if (level == L_ || n_spans == 0) return;
  int64_t count = 0;
  bool band = false;
  for (int i = 0; i < n_spans; ++i) {
    count += spans[i].p1 - spans[i].p0;
    band = band || spans[i].r0 != spans[i].r1;
  }
  if (count < K && !band) return;
  split(node);
  const int32_t first = node_[std::size_t(node)];
  const uint64_t span = uint64_t(1) << (3 * (L_ - level - 1));
  std::array<Span, kOctreeMaxDepth + 1> rest, child;
  std::copy(spans, spans + n_spans, rest.begin());
  for (int c = 0; c < 8; ++c) {
    const uint64_t end = code0 + span * uint64_t(c + 1);
    int m = 0;
    for (int i = 0; i < n_spans; ++i) {
      Span& s = rest[std::size_t(i)];
      const uint64_t* pe = std::lower_bound(s.p0, s.p1, end);
      const uint64_t* re = std::lower_bound(s.r0, s.r1, end);
      if (s.depth > level + 1 && (pe != s.p0 || re != s.r0)) child[std::size_t(m++)] = {s.p0, pe, s.r0, re, s.depth};
      s.p0 = pe;
      s.r0 = re;
    }
    grow(first + c, level + 1, code0 + span * uint64_t(c), child.data(), m, K);
  }
}

// The deepest tree node on the path to `target` whose level is <= target.level, found by climbing from
// node `from` (whose cell is from_cell) to the common ancestor and descending. Its cell goes to *found.
int32_t Octree::walk(int32_t from, OctreeCell fc, const OctreeCell& t, OctreeCell* found) const {
  const int m = std::min(fc.level, t.level);
  const int sf = fc.level - m, st = t.level - m;
  const uint32_t diff = uint32_t((fc.x >> sf) ^ (t.x >> st)) | uint32_t((fc.y >> sf) ^ (t.y >> st)) |
                        uint32_t((fc.z >> sf) ^ (t.z >> st));
  const int common = m - std::bit_width(diff);
  for (int l = fc.level; l > common; --l) from = group_parent_[std::size_t(from - 1) >> 3];
  int level = common;
  for (int32_t next; level < t.level && (next = node_[std::size_t(from)]) >= 0; ++level) {
    const int s = t.level - level - 1;
    from = next + (((t.x >> s) & 1) << 2 | ((t.y >> s) & 1) << 1 | ((t.z >> s) & 1));
  }
  if (found) {
    const int s = t.level - level;
    *found = {level, t.x >> s, t.y >> s, t.z >> s};
  }
  return from;
}

// 2:1 balance across faces and edges. A leaf at level l needs each face- or edge-neighbour cell at
// level l to lie in a leaf of level >= l - 1, i.e. the neighbour's parent to be a tree node. The parents
// of a leaf's face and edge neighbours are its own parent P or P's face and edge neighbours, so the rule
// is equivalently: every face- and edge-neighbour cell of every inner node exists in the tree (one check
// per inner node instead of eight per leaf; inner nodes have leaf or deeper children on every side).
// Finest level first: the splits that make the neighbours of level-l inner nodes exist create inner
// nodes of level < l only, so one sweep from L - 1 down to 2 suffices. Detection runs in parallel on a
// frozen tree; the splits are applied in list order, so the result does not depend on the threads.
// Only forced splits are made: the result is the coarsest balanced refinement.
void Octree::balance() {
  struct Ref {
    int32_t node;
    OctreeCell cell;
  };
  std::vector<std::vector<Ref>> inner(std::size_t(L_) + 1);
  std::vector<Ref> stack{{0, OctreeCell{}}};
  while (!stack.empty()) {
    const Ref r = stack.back();
    stack.pop_back();
    const int32_t first = node_[std::size_t(r.node)];
    if (first < 0) continue;
    inner[std::size_t(r.cell.level)].push_back(r);
    for (int c = 7; c >= 0; --c)
      stack.push_back({first + c, {r.cell.level + 1, 2 * r.cell.x + (c >> 2), 2 * r.cell.y + ((c >> 1) & 1),
                                   2 * r.cell.z + (c & 1)}});
  }
  int off[18][3], k = 0;  // d in {-1,0,1}^3 with one or two non-zero components
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        const int nz = (dx != 0) + (dy != 0) + (dz != 0);
        if (nz == 1 || nz == 2) off[k][0] = dx, off[k][1] = dy, off[k][2] = dz, ++k;
      }
  for (int l = L_ - 1; l >= 2; --l) {  // level-1 cells always exist once the root is split
    const std::vector<Ref>& list = inner[std::size_t(l)];
    const int32_t n = int32_t(1) << l;
    std::vector<std::vector<OctreeCell>> requests(num_chunks(list.size(), kChunk));
    parallel_chunks(list.size(), kChunk, [&](std::size_t b, std::size_t e, std::size_t c) {
      for (std::size_t i = b; i < e; ++i) {
        const Ref& r = list[i];
        for (const auto& d : off) {
          const OctreeCell nb{l, r.cell.x + d[0], r.cell.y + d[1], r.cell.z + d[2]};
          if (nb.x < 0 || nb.y < 0 || nb.z < 0 || nb.x >= n || nb.y >= n || nb.z >= n) continue;
          OctreeCell found;
          walk(r.node, r.cell, nb, &found);
          if (found.level < l) requests[c].push_back(nb);
        }
      }
    });
    for (const auto& chunk : requests)
      for (const OctreeCell& q : chunk) {
        // Split down the path from the coarse leaf to the required cell (an earlier request may have
        // made it already); each split node is an inner node of level < l, checked in a later sweep.
        OctreeCell at;
        int32_t node = walk(0, OctreeCell{}, q, &at);
        while (at.level < l) {
          split(node);
          inner[std::size_t(at.level)].push_back({node, at});
          node = walk(node, at, q, &at);  // one step down, to the child on the path
        }
      }
  }
}

void Octree::collect_leaves() {
  leaves_.clear();
  node_of_leaf_.clear();
  struct Item {
    int32_t node;
    OctreeCell cell;
  };
  std::vector<Item> stack{{0, OctreeCell{}}};
  while (!stack.empty()) {
    const Item it = stack.back();
    stack.pop_back();
    const int32_t first = node_[std::size_t(it.node)];
    if (first < 0) {
      node_[std::size_t(it.node)] = -int32_t(leaves_.size()) - 1;
      node_of_leaf_.push_back(it.node);
      leaves_.push_back(it.cell);
      continue;
    }
    for (int c = 7; c >= 0; --c)  // pushed in reverse: popped in child order
      stack.push_back({first + c,
                       {it.cell.level + 1, 2 * it.cell.x + (c >> 2), 2 * it.cell.y + ((c >> 1) & 1),
                        2 * it.cell.z + (c & 1)}});
  }
}

Octree Octree::build(const std::vector<const Tensor<float>*>& sets, const OctreeOptions& opt) {
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  int64_t total = 0;
  for (std::size_t s = 0; s < sets.size(); ++s) {
    if (!sets[s]) fail("point set " + std::to_string(s), "null pointer");
    const Tensor<float>& P = *sets[s];
    if (P.rows() > 0 && P.cols() != 3)
      fail("point set " + std::to_string(s), "#P x " + std::to_string(P.cols()) + ", expected #P x 3");
    for (int64_t r = 0; r < P.rows(); ++r) {
      if (!P.row(r).allFinite()) fail("point set " + std::to_string(s) + ", row " + std::to_string(r), "non-finite point");
      const Eigen::Vector3d p = P.row(r).transpose().cast<double>();
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    total += P.rows();
  }
  if (total == 0) fail("points", "no points to cover (the root cube is sized from the points)");
  if (!(opt.padding >= 0) || !std::isfinite(opt.padding))
    fail("options", "padding " + std::to_string(opt.padding) + ", expected a finite value >= 0");
  double extent = (hi - lo).maxCoeff();
  if (extent == 0) extent = 1;
  const double side = extent * (1 + 2 * double(opt.padding));
  return build(sets, opt, 0.5 * (lo + hi) - Eigen::Vector3d::Constant(0.5 * side), side);
}

Octree Octree::build(const std::vector<const Tensor<float>*>& sets, const OctreeOptions& opt,
                     const Eigen::Vector3d& root_min, double root_size) {
  std::vector<OctreePoints> graded;
  for (const Tensor<float>* P : sets) graded.push_back({P, -1});
  return build_graded(graded, opt, root_min, root_size);
}

Octree Octree::build_graded(const std::vector<OctreePoints>& sets, const OctreeOptions& opt,
                            const Eigen::Vector3d& root_min, double root_size) {
  if (opt.max_depth < 0 || opt.max_depth > kOctreeMaxDepth)
    fail("options", "max_depth " + std::to_string(opt.max_depth) + ", expected 0.." + std::to_string(kOctreeMaxDepth));
  if (opt.min_points < 1) fail("options", "min_points (K) " + std::to_string(opt.min_points) + ", expected >= 1");
  if (opt.band < 0 || opt.band > 64) fail("options", "band " + std::to_string(opt.band) + ", expected 0..64");
  if (!root_min.allFinite() || !std::isfinite(root_size) || !(root_size > 0))
    fail("root cube", "expected finite corner and size > 0");
  Octree o;
  o.L_ = opt.max_depth;
  o.root_min_ = root_min;
  o.root_size_ = root_size;
  const int L = o.L_;
  // Sorted Morton codes of the voxels holding each point, one group per depth.
  std::vector<DepthGroup> groups(std::size_t(L) + 1);
  for (std::size_t s = 0; s < sets.size(); ++s) {
    const int d = sets[s].depth < 0 ? L : sets[s].depth;
    if (sets[s].depth < -1 || d > L)
      fail("point set " + std::to_string(s), "depth " + std::to_string(sets[s].depth) + ", expected -1 (max_depth) or 0.." + std::to_string(L));
    append_codes(sets[s].points, s, root_min, root_size, L, groups[std::size_t(d)].points);
  }
  std::vector<Span> spans;
  for (int d = 1; d <= L; ++d) {
    DepthGroup& g = groups[std::size_t(d)];
    tbb::parallel_sort(g.points.begin(), g.points.end());
  }
  for (int d = 1; d <= L; ++d) {
    DepthGroup& g = groups[std::size_t(d)];
    if (opt.band > 0) {
      g.band = dilate(seed_cells(groups, d, L, opt.min_points), opt.band, d);
      for (uint64_t& c : g.band) c <<= 3 * (L - d);  // the cell's first voxel: sorted order is kept
    }
    if (!g.points.empty() || !g.band.empty())
      spans.push_back({g.points.data(), g.points.data() + g.points.size(), g.band.data(), g.band.data() + g.band.size(), d});
  }
  o.node_.assign(1, -1);
  o.grow(0, 0, 0, spans.data(), int(spans.size()), opt.min_points);
  std::vector<DepthGroup>().swap(groups);
  o.balance();
  o.collect_leaves();
  return o;
}

int32_t Octree::leaf_containing(int32_t x, int32_t y, int32_t z, int32_t near) const {
  const int32_t n = int32_t(1) << L_;
  if (x < 0 || y < 0 || z < 0 || x >= n || y >= n || z >= n)
    fail("voxel (" + std::to_string(x) + ", " + std::to_string(y) + ", " + std::to_string(z) + ")",
         "outside [0, 2^L)^3");
  const bool hint = near >= 0 && near < int32_t(leaves_.size());
  const int32_t node = hint ? walk(node_of_leaf_[std::size_t(near)], leaves_[std::size_t(near)], {L_, x, y, z}, nullptr)
                            : walk(0, OctreeCell{}, {L_, x, y, z}, nullptr);
  return -node_[std::size_t(node)] - 1;
}

bool Octree::is_split(const OctreeCell& c, int32_t near) const {
  if (c.level < 0 || c.level > L_) return false;
  const int32_t n = int32_t(1) << c.level;
  if (c.x < 0 || c.y < 0 || c.z < 0 || c.x >= n || c.y >= n || c.z >= n) return false;
  const bool hint = near >= 0 && near < int32_t(leaves_.size());
  OctreeCell at;
  const int32_t node = hint ? walk(node_of_leaf_[std::size_t(near)], leaves_[std::size_t(near)], c, &at)
                            : walk(0, OctreeCell{}, c, &at);
  return at.level == c.level && node_[std::size_t(node)] >= 0;
}

OctreeStats Octree::stats() const {
  OctreeStats s;
  s.leaves = int64_t(leaves_.size());
  for (const OctreeCell& c : leaves_) {
    ++s.leaves_at_depth[std::size_t(c.level)];
    s.depth = std::max(s.depth, c.level);
  }
  return s;
}

}  // namespace mneu
