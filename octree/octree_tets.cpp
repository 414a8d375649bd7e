// octree/octree_tets.cpp: conforming tets on the leaves of a 2:1 face+edge balanced octree.
//
// Why it conforms. Write a leaf's 3x3x3 lattice q in {0,1,2}^3 (corner + q * side/2): corners, edge
// midpoints (one q_a = 1), face centres (two), the centre (three). The nodes are all leaf corners and
// the centres of transition leaves; centres lie inside their leaf, so they are on no face.
//  1. Nodes on a leaf A's closed face are only its corners, edge midpoints and face centre. A node there
//     is a corner of a leaf B touching A along a face patch or an edge segment; 2:1 face+edge balance
//     makes B at most one level finer, so its corners lie on the half lattice of A.
//  2. A's edge midpoint is a node iff one of the three other same-size cells around that edge is split
//     (then, by balance, its children at the edge are leaves with the midpoint as corner); A's face
//     centre is a node iff the same-size cell across that face is split (then its four children on the
//     face are leaves, so the four edge midpoints are nodes too). These are the tests below.
//  3. Each leaf face F is triangulated by a rule T(F, nodes on F) that reads only F's position in the
//     global frame and the node set, never which leaf asks: with the face centre, the four quarters, each
//     cut along its (u0,v0)-(u1,v1) diagonal (u < v the two other axes); without it, the diagonal
//     (0,0)-(2,2) if no edge midpoint is present, else a fan from the first present midpoint in the
//     order (1,0), (2,1), (1,2), (0,1) (never degenerate: the fan apex's neighbours on its side are
//     adjacent to it on the ring). Two leaves sharing a face of equal size see the same F and nodes,
//     so the same triangles. A leaf B across a quarter Q of a coarser A's face: by 1 and 2, Q holds only
//     its 4 corners, and T(Q) is its min-max diagonal, which is exactly A's triangulation of quarter Q.
//  4. Kuhn leaves (no present midpoint or face centre) cut every face along its min-max diagonal
//     (grid.hpp's split), which is T(F) for a face with corners only. Both faces of a leaf meeting at an
//     edge include its midpoint iff it is a node, so each leaf's boundary is one closed triangulated
//     surface, and the pyramid tets (centre + boundary triangle) fill the leaf (the leaf is star-shaped
//     from its centre; no triangle contains the centre in its plane, so no tet is degenerate).
// Hence every interior triangle is shared by exactly the two tets on its sides (the tests check this
// with a face map, and that the volumes tile the root cube).
#include <mneu/octree/octree_tets.hpp>

#include <bit>
#include <limits>
#include <string>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

namespace {

constexpr std::size_t kLeavesPerChunk = 2048;
constexpr uint32_t kCornerBits = (1u << 0) | (1u << 2) | (1u << 6) | (1u << 8) | (1u << 18) | (1u << 20) |
                                 (1u << 24) | (1u << 26);
constexpr int kCentre = 13;  // q = (1,1,1)

constexpr int bit_of(int i, int j, int k) { return 9 * i + 3 * j + k; }

[[noreturn]] void internal(const std::string& where, const std::string& what) {
  throw Error("octree_tets", where, "internal error (tree not balanced?): " + what);
}

// Which lattice points of leaf `li` are nodes (27 bits), from the split state of its 18 face and edge
// neighbours at its own level (corners always; see the top of the file).
uint32_t present_mask(const Octree& o, int32_t li) {
  const OctreeCell& c = o.leaves()[std::size_t(li)];
  if (c.level == o.max_depth()) return kCornerBits;  // nothing is finer than a voxel
  bool split[3][3][3] = {};
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        const int nz = (dx != 0) + (dy != 0) + (dz != 0);
        if (nz == 1 || nz == 2)
          split[dx + 1][dy + 1][dz + 1] = o.is_split({c.level, c.x + dx, c.y + dy, c.z + dz}, li);
      }
  uint32_t mask = kCornerBits;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) {
        const int ones = (i == 1) + (j == 1) + (k == 1);
        if (ones == 0 || ones == 3) continue;
        // The same-size cells around q other than the leaf: offset -1 or 0 where q_a = 0, 0 or +1 where
        // q_a = 2, 0 where q_a = 1.
        const int q[3] = {i, j, k};
        int lo[3], hi[3];
        for (int a = 0; a < 3; ++a) lo[a] = q[a] == 0 ? -1 : 0, hi[a] = q[a] == 2 ? 1 : 0;
        bool any = false;
        for (int dx = lo[0]; dx <= hi[0]; ++dx)
          for (int dy = lo[1]; dy <= hi[1]; ++dy)
            for (int dz = lo[2]; dz <= hi[2]; ++dz)
              if (dx || dy || dz) any = any || split[dx + 1][dy + 1][dz + 1];
        if (any) mask |= 1u << bit_of(i, j, k);
      }
  if (mask != kCornerBits) mask |= 1u << kCentre;
  return mask;
}

// Lattice points a leaf lists as its own nodes: those whose voxel (the one they are the lowest corner of,
// clamped into the root) lies in the leaf, i.e. q_a in {0, 1}, or q_a = 2 on the root's upper faces.
uint32_t owned_mask(const OctreeCell& c, uint32_t present) {
  const int32_t last = (int32_t(1) << c.level) - 1;
  const bool top[3] = {c.x == last, c.y == last, c.z == last};
  uint32_t m = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k)
        if ((i < 2 || top[0]) && (j < 2 || top[1]) && (k < 2 || top[2])) m |= 1u << bit_of(i, j, k);
  return m & present;
}

struct Tri {
  int p[3][3];  // three lattice points
};

// T(F): the triangles of face (axis a, side in {0, 2}) of a leaf with node mask `mask`.
int face_triangles(uint32_t mask, int a, int side, Tri* out) {
  const int u = a == 0 ? 1 : 0, v = a == 2 ? 1 : 2;
  auto pt = [&](int uu, int vv, int* p) { p[a] = side, p[u] = uu, p[v] = vv; };
  auto has = [&](int uu, int vv) {
    int p[3];
    pt(uu, vv, p);
    return (mask >> bit_of(p[0], p[1], p[2])) & 1u;
  };
  auto tri = [&](Tri& t, int u0, int v0, int u1, int v1, int u2, int v2) {
    pt(u0, v0, t.p[0]), pt(u1, v1, t.p[1]), pt(u2, v2, t.p[2]);
  };
  int n = 0;
  if (has(1, 1)) {
    if (!(has(1, 0) && has(2, 1) && has(1, 2) && has(0, 1))) internal("face", "centre without its edge midpoints");
    for (int u0 = 0; u0 < 2; ++u0)
      for (int v0 = 0; v0 < 2; ++v0) {
        tri(out[n++], u0, v0, u0 + 1, v0, u0 + 1, v0 + 1);
        tri(out[n++], u0, v0, u0 + 1, v0 + 1, u0, v0 + 1);
      }
    return n;
  }
  // The boundary ring, counter-clockwise in (u, v), midpoints where present.
  static constexpr int kRing[8][2] = {{0, 0}, {1, 0}, {2, 0}, {2, 1}, {2, 2}, {1, 2}, {0, 2}, {0, 1}};
  int ring[8], len = 0, apex = -1;
  for (int r = 0; r < 8; ++r) {
    const bool mid = r & 1;
    if (mid && !has(kRing[r][0], kRing[r][1])) continue;
    if (mid && apex < 0) apex = len;
    ring[len++] = r;
  }
  if (apex < 0) {
    tri(out[n++], 0, 0, 2, 0, 2, 2);
    tri(out[n++], 0, 0, 2, 2, 0, 2);
    return n;
  }
  for (int j = 1; j + 1 < len; ++j) {
    const int r0 = ring[apex], r1 = ring[(apex + j) % len], r2 = ring[(apex + j + 1) % len];
    tri(out[n++], kRing[r0][0], kRing[r0][1], kRing[r1][0], kRing[r1][1], kRing[r2][0], kRing[r2][1]);
  }
  return n;
}

int64_t det3(const int* p0, const int* p1, const int* p2, const int* p3) {
  int64_t a[3], b[3], c[3];
  for (int i = 0; i < 3; ++i) a[i] = p1[i] - p0[i], b[i] = p2[i] - p0[i], c[i] = p3[i] - p0[i];
  return a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0]);
}

// A tet as 4 lattice bits, positively oriented in the lattice (and so in space).
void emit(const int* p0, const int* p1, const int* p2, const int* p3, int* out) {
  const int64_t d = det3(p0, p1, p2, p3);
  if (d == 0) internal("leaf", "degenerate tet");
  const int* q[4] = {p0, d > 0 ? p1 : p2, d > 0 ? p2 : p1, p3};
  for (int r = 0; r < 4; ++r) out[r] = bit_of(q[r][0], q[r][1], q[r][2]);
}

// grid.hpp's Kuhn split of a cube, as lattice bits.
struct KuhnBits {
  int t[6][4];
  KuhnBits() {
    for (int i = 0; i < 6; ++i) {
      int p[4][3];
      for (int r = 0; r < 4; ++r)
        for (int a = 0; a < 3; ++a) p[r][a] = 2 * ((kKuhnTets[i][r] >> (2 - a)) & 1);
      emit(p[0], p[1], p[2], p[3], t[i]);
    }
  }
};
const KuhnBits& kuhn_bits() {
  static const KuhnBits k;
  return k;
}

bool is_kuhn(uint32_t mask) { return !(mask & (1u << kCentre)); }

// Number of tets of a leaf, without building them.
int count_tets(uint32_t mask) {
  if (is_kuhn(mask)) return 6;
  int n = 0;
  for (int a = 0; a < 3; ++a)
    for (int side = 0; side <= 2; side += 2) {
      const int u = a == 0 ? 1 : 0, v = a == 2 ? 1 : 2;
      int mids = 0;
      bool centre = false;
      for (int uu = 0; uu < 3; ++uu)
        for (int vv = 0; vv < 3; ++vv) {
          if ((uu + vv) % 2 == 0 && !(uu == 1 && vv == 1)) continue;  // corners
          int p[3];
          p[a] = side, p[u] = uu, p[v] = vv;
          if (!((mask >> bit_of(p[0], p[1], p[2])) & 1u)) continue;
          if (uu == 1 && vv == 1)
            centre = true;
          else
            ++mids;
        }
      n += centre ? 8 : mids == 0 ? 2 : mids + 2;
    }
  return n;
}

// The tets of a transition leaf: pyramids from the centre over T(F) of each face. Returns the count.
int transition_tets(uint32_t mask, int (*out)[4]) {
  static constexpr int kC[3] = {1, 1, 1};
  Tri tris[8];
  int n = 0;
  for (int a = 0; a < 3; ++a)
    for (int side = 0; side <= 2; side += 2) {
      const int nt = face_triangles(mask, a, side, tris);
      for (int t = 0; t < nt; ++t) emit(kC, tris[t].p[0], tris[t].p[1], tris[t].p[2], out[n++]);
    }
  return n;
}

// Pass 1 of octree_tets: node masks, owned nodes and prefix sums of nodes and tets per leaf.
struct LeafCounts {
  std::vector<uint32_t> mask, owned;
  std::vector<int64_t> node_base, tet_base;  // #leaves + 1
};

LeafCounts count_leaves(const Octree& o) {
  const std::vector<OctreeCell>& leaves = o.leaves();
  const std::size_t nl = leaves.size();
  LeafCounts lc{std::vector<uint32_t>(nl), std::vector<uint32_t>(nl), std::vector<int64_t>(nl + 1, 0),
                std::vector<int64_t>(nl + 1, 0)};
  parallel_chunks(nl, kLeavesPerChunk, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t i = b; i < e; ++i) {
      lc.mask[i] = present_mask(o, int32_t(i));
      lc.owned[i] = owned_mask(leaves[i], lc.mask[i]);
      lc.node_base[i + 1] = std::popcount(lc.owned[i]);
      lc.tet_base[i + 1] = count_tets(lc.mask[i]);
    }
  });
  for (std::size_t i = 0; i < nl; ++i) lc.node_base[i + 1] += lc.node_base[i], lc.tet_base[i + 1] += lc.tet_base[i];
  return lc;
}

}  // namespace

OctreeStats octree_tet_counts(const Octree& o) {
  const LeafCounts lc = count_leaves(o);
  OctreeStats st = o.stats();
  st.nodes = lc.node_base.back();
  st.tets = lc.tet_base.back();
  return st;
}

TetMesh octree_tets(const Octree& o, OctreeStats* stats, std::vector<int32_t>* tet_leaf) {
  const std::vector<OctreeCell>& leaves = o.leaves();
  const std::size_t nl = leaves.size();
  const int L = o.max_depth();
  const int32_t nvox = int32_t(1) << L;

  const LeafCounts lc = count_leaves(o);
  const std::vector<uint32_t>&mask = lc.mask, &owned = lc.owned;
  const std::vector<int64_t>&node_base = lc.node_base, &tet_base = lc.tet_base;
  const int64_t nn = node_base[nl], nt = tet_base[nl];
  if (nn > std::numeric_limits<int32_t>::max())
    throw Error("octree_tets", "nodes", std::to_string(nn) + " nodes exceed int32 indices");

  TetMesh tm;
  tm.nodes.resize(nn, 3);
  tm.tets.resize(nt, 4);
  if (tet_leaf) tet_leaf->assign(std::size_t(nt), 0);
  const double step = o.root_size() / double(int64_t(2) << L);  // lattice unit: half a voxel
  const KuhnBits& kuhn = kuhn_bits();

  // Pass 2: positions of owned nodes and the tets, each node index taken from its owner leaf.
  parallel_chunks(nl, kLeavesPerChunk, [&](std::size_t b, std::size_t e, std::size_t) {
    int tets[48][4];
    for (std::size_t i = b; i < e; ++i) {
      const OctreeCell& c = leaves[i];
      const int64_t h = int64_t(1) << (L - c.level);  // half the leaf side, in lattice units
      const int64_t base[3] = {2 * h * c.x, 2 * h * c.y, 2 * h * c.z};
      int32_t index[27];
      for (uint32_t bits = mask[i]; bits; bits &= bits - 1) {
        const int q = std::countr_zero(bits);
        const int64_t Q[3] = {base[0] + h * (q / 9), base[1] + h * (q / 3 % 3), base[2] + h * (q % 3)};
        if ((owned[i] >> q) & 1u) {
          const int64_t id = node_base[i] + std::popcount(owned[i] & ((1u << q) - 1));
          index[q] = int32_t(id);
          for (int a = 0; a < 3; ++a) tm.nodes(id, a) = float(o.root_min()[a] + double(Q[a]) * step);
          continue;
        }
        int32_t v[3];
        for (int a = 0; a < 3; ++a) v[a] = int32_t(std::min<int64_t>(Q[a] / 2, nvox - 1));
        const int32_t w = o.leaf_containing(v[0], v[1], v[2], int32_t(i));
        const OctreeCell& oc = leaves[std::size_t(w)];
        const int64_t ho = int64_t(1) << (L - oc.level);
        const int64_t ob[3] = {2 * ho * oc.x, 2 * ho * oc.y, 2 * ho * oc.z};
        int r[3];
        for (int a = 0; a < 3; ++a) {
          const int64_t d = Q[a] - ob[a];
          if (d < 0 || d % ho != 0 || d / ho > 2) internal("leaf " + std::to_string(i), "node off its owner's lattice");
          r[a] = int(d / ho);
        }
        const int qb = bit_of(r[0], r[1], r[2]);
        if (!((owned[std::size_t(w)] >> qb) & 1u))
          internal("leaf " + std::to_string(i), "node not listed by its owner leaf " + std::to_string(w));
        index[q] = int32_t(node_base[std::size_t(w)] + std::popcount(owned[std::size_t(w)] & ((1u << qb) - 1)));
      }
      const bool k = is_kuhn(mask[i]);
      const int n = k ? 6 : transition_tets(mask[i], tets);
      const int (*t4)[4] = k ? kuhn.t : tets;
      if (n != tet_base[i + 1] - tet_base[i]) internal("leaf " + std::to_string(i), "tet count");
      for (int t = 0; t < n; ++t) {
        const int64_t row = tet_base[i] + t;
        for (int r = 0; r < 4; ++r) tm.tets(row, r) = index[t4[t][r]];
        if (tet_leaf) (*tet_leaf)[std::size_t(row)] = int32_t(i);
      }
    }
  });
  if (stats) {
    *stats = o.stats();
    stats->nodes = nn;
    stats->tets = nt;
  }
  return tm;
}

}  // namespace mneu
