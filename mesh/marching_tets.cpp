// mesh/marching_tets.cpp: differentiable marching tetrahedra (paper Sec. 3.2).
//
// Both grids go through the same three steps:
//  1. topology, in fixed chunks in parallel: per tet, the sign mask and the case table give triangles as
//     triples of global edge keys (regular grid: key = lower node * 7 + dir - 1; TetMesh: a << 32 | b);
//  2. the sorted unique keys are the vertices (one per crossing edge, in (a, b) order for both key kinds);
//  3. geometry, in fixed chunks: each vertex from its edge (eq. vertex_position); each triangle corner
//     through its chunk's short sorted key list (compress) to the global vertex index.
// Every chunk writes to its own slot; slots are joined in chunk order. Nothing depends on the thread count.
#include <mneu/mesh/marching_tets.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include <Eigen/Geometry>
#include <tbb/parallel_sort.h>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {
namespace {

constexpr std::size_t kCubesPerChunk = 1 << 16;  // regular grid: whole x-slabs of about this many cubes
constexpr std::size_t kTetsPerChunk = 1 << 16;
constexpr std::size_t kVertsPerChunk = 1 << 14;

// Tet-local edges: edge e joins tet vertices kTetEdge[e][0] and kTetEdge[e][1].
constexpr int kTetEdge[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};

// The 16 cases. Index: bit q set when tet vertex q is outside (s_q > 0). Entries: triangles as triples of
// tet-local edges. For a positively oriented tet (det(p1-p0, p2-p0, p3-p0) > 0) and any even permutation
// (a, b, c, d) of (0, 1, 2, 3) (it is positively oriented too):
//  - a alone inside:          triangle (ab, ac, ad); its normal points away from a, i.e. outwards;
//  - a alone outside:         triangle (ab, ad, ac), the same reversed;
//  - a, b inside, c, d out:   quad (ac, ad, bd, bc), cut along ac-bd into (ac, ad, bd), (ac, bd, bc).
// (Check for a=0 at the origin, b, c, d = e_x, e_y, e_z: (e_y - e_x) x (e_z - e_x) = e_x + e_y + e_z.)
// The quad is cut along a fixed diagonal, so the triangles depend on the signs alone; neither triangle
// can be degenerate (ac, ad lie in face acd, bd meets that face only at d; likewise for abc and bd).
// Case m and case 15-m are the same triangles reversed. A test checks every case against the gradient of
// the linear interpolant on random tets.
struct TetCase {
  int n;
  int e[2][3];
};
constexpr TetCase kCases[16] = {
    {0, {}},                          // 0000 all inside
    {1, {{0, 2, 1}}},                 // 0001 0 outside
    {1, {{0, 3, 4}}},                 // 0010 1 outside
    {2, {{1, 3, 4}, {1, 4, 2}}},      // 0011 2, 3 inside
    {1, {{1, 5, 3}}},                 // 0100 2 outside
    {2, {{3, 0, 2}, {3, 2, 5}}},      // 0101 1, 3 inside
    {2, {{0, 1, 5}, {0, 5, 4}}},      // 0110 0, 3 inside
    {1, {{2, 5, 4}}},                 // 0111 3 inside
    {1, {{2, 4, 5}}},                 // 1000 3 outside
    {2, {{0, 4, 5}, {0, 5, 1}}},      // 1001 1, 2 inside
    {2, {{2, 0, 3}, {2, 3, 5}}},      // 1010 0, 2 inside
    {1, {{1, 3, 5}}},                 // 1011 2 inside
    {2, {{1, 2, 4}, {1, 4, 3}}},      // 1100 0, 1 inside
    {1, {{0, 4, 3}}},                 // 1101 1 inside
    {1, {{0, 1, 2}}},                 // 1110 0 inside
    {0, {}},                          // 1111 all outside
};

// Paper eq. sign, with s_i = value_i - s: outside iff s_i > 0. Every sign in this file is this expression,
// so the cube test, the tet mask and the vertex weight always agree (also under flush-to-zero).
template <class S>
inline bool outside(S value, S s) {
  return value - s > S(0);
}

struct Topology {
  std::vector<std::vector<int32_t>> tri;    // per chunk: 3 corners per triangle, as indices into local
  std::vector<std::vector<int64_t>> local;  // per chunk: the sorted unique edge keys its triangles use
  std::vector<int64_t> keys;                // sorted unique keys of all crossing edges = the vertices
};

// Turns a chunk's triangle corners (edge keys, in emission order) into its sorted unique key list and
// per-corner indices into it: an open-addressing hash gives each key a first-use id (about 6 corners share
// a key, so this is cheaper than sorting all corners), then only the unique keys are sorted. The hash is a
// fixed function of the key: the result never depends on anything but the corners.
void compress(const std::vector<int64_t>& corners, std::vector<int64_t>& local, std::vector<int32_t>& tri) {
  int bits = 4;
  while ((std::size_t(1) << bits) < corners.size()) ++bits;  // capacity >= #corners >= #keys: load <= 1
  const std::size_t cap = std::size_t(1) << bits, wrap = cap - 1;
  std::vector<int64_t> slot_key(cap, -1);  // keys are >= 0
  std::vector<int32_t> slot_id(cap);
  std::vector<int64_t> uniq;
  tri.resize(corners.size());
  for (std::size_t q = 0; q < corners.size(); ++q) {
    const int64_t key = corners[q];
    std::size_t h = std::size_t((uint64_t(key) * 0x9E3779B97F4A7C15ull) >> (64 - bits));
    while (slot_key[h] != -1 && slot_key[h] != key) h = (h + 1) & wrap;
    if (slot_key[h] == -1) {
      slot_key[h] = key;
      slot_id[h] = int32_t(uniq.size());
      uniq.push_back(key);
    }
    tri[q] = slot_id[h];
  }
  std::vector<int32_t> order(uniq.size()), rank(uniq.size());
  for (std::size_t u = 0; u < uniq.size(); ++u) order[u] = int32_t(u);
  std::sort(order.begin(), order.end(),
            [&](int32_t a, int32_t b) { return uniq[std::size_t(a)] < uniq[std::size_t(b)]; });
  local.resize(uniq.size());
  for (std::size_t r = 0; r < order.size(); ++r) {
    local[r] = uniq[std::size_t(order[r])];
    rank[std::size_t(order[r])] = int32_t(r);
  }
  for (int32_t& t : tri) t = rank[std::size_t(t)];
}

[[noreturn]] void fail(const std::string& where, const std::string& detail) {
  throw Error("marching_tets", where, detail);
}

// Step 1 on the regular grid. Chunks are x-slabs of cubes [i0, i1); a chunk keeps the keys whose lower
// node has x < i1 (the last chunk keeps all). A key with lower node at x = i1 lies in the face x = i1,
// which the next chunk's cubes share, and a crossing edge yields a vertex in every tet around it: so the
// next chunk has that key as its own, and the kept lists, concatenated in chunk order, are the sorted
// unique keys with no global sort.
template <class S>
Topology regular_topology(const RegularGrid& g, const S* values, S s) {
  const int64_t n = g.n, m = n - 1, nn = n * n;
  int64_t koff[6][6];  // key of tet t's edge e relative to 7 * (cube's lowest node)
  for (int t = 0; t < 6; ++t)
    for (int e = 0; e < 6; ++e) {
      const int c0 = kKuhnTets[t][kTetEdge[e][0]], c1 = kKuhnTets[t][kTetEdge[e][1]];
      // Kuhn tets are chains 0 < e_a < e_a+e_b < 7 in the subset order: c0 & c1 is the lower corner.
      koff[t][e] = g.corner_offset(c0 & c1) * 7 + ((c0 ^ c1) - 1);
    }
  const std::size_t slabs = std::max<std::size_t>(1, kCubesPerChunk / std::size_t(m * m));
  const std::size_t nchunks = num_chunks(std::size_t(m), slabs);
  Topology top;
  top.tri.resize(nchunks);
  top.local.resize(nchunks);
  std::vector<std::vector<int64_t>> own(nchunks);
  parallel_chunks(std::size_t(m), slabs, [&](std::size_t i0, std::size_t i1, std::size_t c) {
    std::vector<int64_t> out;
    // One row's z-columns: n words of scratch per chunk. 32-bit (not bytes, which may alias the values and
    // would block vectorisation), one lane per float.
    std::vector<uint32_t> col(static_cast<std::size_t>(n));
    for (int64_t i = int64_t(i0); i < int64_t(i1); ++i)
      for (int64_t j = 0; j < m; ++j) {
        const S* r00 = values + (i * n + j) * n;  // the 4 node rows along z around cube row (i, j)
        const S *r01 = r00 + n, *r10 = r00 + nn, *r11 = r10 + n;
        // Corner c = 4dx+2dy+dz has bit c of the cube mask; col[k] holds the dz = 0 bits of z-column k.
        // Written as a plain loop with and/or reductions so that it vectorises: most rows are uniform.
        uint32_t all = 0xFF, any = 0;
        for (int64_t k = 0; k < n; ++k) {
          const uint32_t b = uint32_t(outside(r00[k], s)) | uint32_t(outside(r01[k], s)) << 2 |
                             uint32_t(outside(r10[k], s)) << 4 | uint32_t(outside(r11[k], s)) << 6;
          col[std::size_t(k)] = b;
          all &= b;
          any |= b;
        }
        if (any == 0 || all == 0x55) continue;  // the whole row of cubes is inside, or outside
        for (int64_t k = 0; k < m; ++k) {
          const uint32_t mask = col[std::size_t(k)] | col[std::size_t(k + 1)] << 1;
          if (mask == 0 || mask == 0xFF) continue;  // the per-cube sign test: only mixed cubes work
          const int64_t base7 = ((i * n + j) * n + k) * 7;
          for (int t = 0; t < 6; ++t) {
            unsigned tm = 0;
            for (int q = 0; q < 4; ++q) tm |= ((mask >> kKuhnTets[t][q]) & 1u) << q;
            const TetCase& tc = kCases[tm];
            for (int f = 0; f < tc.n; ++f)
              for (int r = 0; r < 3; ++r) out.push_back(base7 + koff[t][tc.e[f][r]]);
          }
        }
      }
    compress(out, top.local[c], top.tri[c]);
    const auto& k = top.local[c];
    own[c].assign(k.begin(),
                  c + 1 < nchunks ? std::lower_bound(k.begin(), k.end(), int64_t(i1) * nn * 7) : k.end());
  });
  std::size_t total = 0;
  for (const auto& k : own) total += k.size();
  top.keys.reserve(total);
  for (const auto& k : own) top.keys.insert(top.keys.end(), k.begin(), k.end());
  return top;
}

// Step 1 on an explicit TetMesh. Orientation comes from the node positions (an octree may list its tets
// either way): a negative tet is read with vertices 1 and 2 swapped. Errors are reported for the first
// offending tet in tet order, whatever the thread count.
template <class S>
Topology tetmesh_topology(const TetMesh& tm, const S* values, S s) {
  const int64_t nt = tm.tets.rows(), nn = tm.nodes.rows();
  if (nn > 0 && tm.nodes.cols() != 3)
    fail("nodes", "#nodes x " + std::to_string(tm.nodes.cols()) + ", expected #nodes x 3");
  const std::size_t nchunks = num_chunks(std::size_t(nt), kTetsPerChunk);
  Topology top;
  top.tri.resize(nchunks);
  top.local.resize(nchunks);
  std::vector<std::pair<int64_t, std::string>> bad(nchunks, {-1, ""});
  parallel_chunks(std::size_t(nt), kTetsPerChunk, [&](std::size_t b, std::size_t e, std::size_t c) {
    std::vector<int64_t> out;
    for (int64_t t = int64_t(b); t < int64_t(e); ++t) {
      int64_t v[4];
      unsigned mask = 0;
      for (int q = 0; q < 4; ++q) {
        v[q] = tm.tets(t, q);
        if (v[q] < 0 || v[q] >= nn) {
          bad[c] = {t, "node index " + std::to_string(v[q]) + " outside [0, " + std::to_string(nn) + ")"};
          return;
        }
        mask |= unsigned(outside(values[v[q]], s)) << q;
      }
      if (mask == 0 || mask == 15) continue;
      Eigen::Vector3d p[4];
      for (int q = 0; q < 4; ++q) p[q] = tm.nodes.row(v[q]).transpose().cast<double>();
      const double det = (p[1] - p[0]).dot((p[2] - p[0]).cross(p[3] - p[0]));
      if (!(det != 0.0) || !std::isfinite(det)) {
        bad[c] = {t, "zero-volume or non-finite tet crosses the threshold"};
        return;
      }
      if (det < 0) {
        std::swap(v[1], v[2]);
        mask = (mask & 9u) | ((mask >> 1) & 2u) | ((mask << 1) & 4u);
      }
      const TetCase& tc = kCases[mask];
      for (int f = 0; f < tc.n; ++f)
        for (int r = 0; r < 3; ++r) {
          const int64_t a = v[kTetEdge[tc.e[f][r]][0]], bb = v[kTetEdge[tc.e[f][r]][1]];
          out.push_back(std::min(a, bb) << 32 | std::max(a, bb));
        }
    }
    compress(out, top.local[c], top.tri[c]);
  });
  for (std::size_t c = 0; c < nchunks; ++c)
    if (bad[c].first >= 0) fail("tet " + std::to_string(bad[c].first), bad[c].second);
  for (const auto& k : top.local) top.keys.insert(top.keys.end(), k.begin(), k.end());
  tbb::parallel_sort(top.keys.begin(), top.keys.end());
  top.keys.erase(std::unique(top.keys.begin(), top.keys.end()), top.keys.end());
  return top;
}

// Steps 2 and 3. decode(key) -> (a, b); pos(node) -> float position.
template <class S, class Decode, class Pos>
MarchingTetsResultT<S> assemble(const Topology& top, const Decode& decode, const Pos& pos, const S* values,
                                S s) {
  const int64_t nv = int64_t(top.keys.size());
  if (nv > std::numeric_limits<int32_t>::max())
    fail("vertices", std::to_string(nv) + " vertices do not fit int32 face indices");
  MarchingTetsResultT<S> r;
  r.V.resize(nv, 3);
  r.edge.resize(nv, 2);
  r.w.resize(nv);
  const S lo = S(kWeightClamp), hi = S(1) - S(kWeightClamp);
  std::vector<int64_t> bad(num_chunks(std::size_t(nv), kVertsPerChunk), -1);
  parallel_chunks(std::size_t(nv), kVertsPerChunk, [&](std::size_t b, std::size_t e, std::size_t c) {
    for (int64_t v = int64_t(b); v < int64_t(e); ++v) {
      const auto [na, nb] = decode(top.keys[v]);
      const S sa = values[na] - s, sb = values[nb] - s;
      // eq. vertex_position: p = (v_a s_b - v_b s_a) / (s_b - s_a) = (1 - w) v_a + w v_b. The edge crosses,
      // so s_a - s_b != 0 and w is finite whenever s_a, s_b are.
      const S w = std::clamp(sa / (sa - sb), lo, hi);
      const Eigen::Matrix<S, 1, 3> pa = pos(na).transpose().template cast<S>();
      const Eigen::Matrix<S, 1, 3> pb = pos(nb).transpose().template cast<S>();
      const Eigen::Matrix<S, 1, 3> p = (S(1) - w) * pa + w * pb;
      if (!std::isfinite(sa) || !std::isfinite(sb) || !p.allFinite()) {
        if (bad[c] < 0) bad[c] = v;
        continue;
      }
      for (int q = 0; q < 3; ++q) r.V(v, q) = p[q];  // (not row(v) = p: GCC 12 warns on Eigen's packet path)
      r.edge(v, 0) = na;
      r.edge(v, 1) = nb;
      r.w[v] = w;
    }
  });
  for (int64_t v : bad)
    if (v >= 0) {
      const auto [na, nb] = decode(top.keys[v]);
      fail("node " + std::to_string(std::isfinite(double(values[na]) - double(s)) ? nb : na),
           "non-finite sdf value or node position on crossing edge (" + std::to_string(na) + ", " +
               std::to_string(nb) + "): values " + std::to_string(double(values[na])) + ", " +
               std::to_string(double(values[nb])));
    }
  std::vector<int64_t> first(top.tri.size() + 1, 0);
  for (std::size_t c = 0; c < top.tri.size(); ++c) first[c + 1] = first[c] + int64_t(top.tri[c].size() / 3);
  r.F.resize(first.back(), 3);
  std::vector<char> missing(top.tri.size(), 0);
  parallel_chunks(top.tri.size(), 1, [&](std::size_t c, std::size_t, std::size_t) {
    // Global index of each of the chunk's keys (sorted, so each search starts where the last ended).
    const std::vector<int64_t>& loc = top.local[c];
    std::vector<int32_t> gid(loc.size());
    auto from = top.keys.begin();
    for (std::size_t q = 0; q < loc.size(); ++q) {
      from = std::lower_bound(from, top.keys.end(), loc[q]);
      if (from == top.keys.end() || *from != loc[q]) {
        missing[c] = 1;
        return;
      }
      gid[q] = int32_t(from - top.keys.begin());
    }
    const std::vector<int32_t>& tc = top.tri[c];
    for (std::size_t q = 0; q < tc.size(); ++q)
      r.F(first[c] + int64_t(q / 3), int(q % 3)) = gid[std::size_t(tc[q])];
  });
  for (char m : missing)
    if (m) fail("", "internal: a triangle's edge has no vertex (chunk ownership broken)");
  return r;
}

}  // namespace

template <class S>
MarchingTetsResultT<S> marching_tets(const RegularGrid& g, const S* values, std::type_identity_t<S> s) {
  validate_grid(g);
  const Topology top = regular_topology<S>(g, values, s);
  auto decode = [&g](int64_t key) {
    const int64_t a = key / 7;
    return std::pair<int64_t, int64_t>(a, a + g.corner_offset(int(key % 7) + 1));
  };
  auto pos = [&g](int64_t node) { return g.node(node); };
  return assemble<S>(top, decode, pos, values, s);
}

template <class S>
MarchingTetsResultT<S> marching_tets(const TetMesh& tm, const S* values, std::type_identity_t<S> s) {
  const Topology top = tetmesh_topology<S>(tm, values, s);
  auto decode = [](int64_t key) { return std::pair<int64_t, int64_t>(key >> 32, key & 0xffffffffll); };
  auto pos = [&tm](int64_t node) { return Eigen::Vector3f(tm.nodes.row(node).transpose()); };
  return assemble<S>(top, decode, pos, values, s);
}

namespace {

// The backward pass, one block with its equations. With s_a = value_a - s, s_b = value_b - s, D = s_a - s_b:
//     w = s_a / D,          dw/ds_a = -s_b / D^2,      dw/ds_b = s_a / D^2,
//     p = v_a + w (v_b - v_a),
//     dp/ds_a = -s_b (v_b - v_a) / D^2 = s_b (v_a - v_b) / (s_b - s_a)^2,
//     dp/ds_b =  s_a (v_b - v_a) / D^2,
// (the same as differentiating p = (v_a s_b - v_b s_a) / (s_b - s_a) directly), and ds/dvalue = 1, so
//     dL/dvalue_a += (dL/dp . (v_b - v_a)) * (-s_b / D^2),
//     dL/dvalue_b += (dL/dp . (v_b - v_a)) * ( s_a / D^2).
// (dL/d threshold would be minus the sum of both.) The clamp on w is ignored here (straight-through), see
// the header. Contributions are sorted by (node, vertex, endpoint) and summed in double in that order.
template <class S, class Pos>
SparseNodeGradT<S> backward(int64_t num_nodes, const S* values, S s, const MarchingTetsResultT<S>& r,
                            const Tensor<S>& dL_dV, const Pos& pos) {
  const int64_t nv = r.edge.rows();
  if (dL_dV.rows() != nv || dL_dV.cols() != 3)
    throw Error("marching_tets_backward", "dL_dV", std::to_string(dL_dV.rows()) + " x " +
                                                       std::to_string(dL_dV.cols()) + ", expected " +
                                                       std::to_string(nv) + " x 3");
  struct Contrib {
    int64_t node, seq;
    double g;
  };
  std::vector<Contrib> contrib(std::size_t(2 * nv));
  std::vector<int64_t> bad(num_chunks(std::size_t(nv), kVertsPerChunk), -1);
  parallel_chunks(std::size_t(nv), kVertsPerChunk, [&](std::size_t b, std::size_t e, std::size_t c) {
    for (int64_t v = int64_t(b); v < int64_t(e); ++v) {
      const int64_t na = r.edge(v, 0), nb = r.edge(v, 1);
      if (na < 0 || nb < 0 || na >= num_nodes || nb >= num_nodes ||
          outside(values[na], s) == outside(values[nb], s)) {
        if (bad[c] < 0) bad[c] = v;
        continue;
      }
      const double sa = double(values[na] - s), sb = double(values[nb] - s), D = sa - sb;
      const Eigen::Vector3d dv = pos(nb).template cast<double>() - pos(na).template cast<double>();
      const double gdv = dL_dV.row(v).template cast<double>().dot(dv.transpose());
      contrib[std::size_t(2 * v)] = {na, 2 * v, gdv * (-sb / (D * D))};
      contrib[std::size_t(2 * v + 1)] = {nb, 2 * v + 1, gdv * (sa / (D * D))};
    }
  });
  for (int64_t v : bad)
    if (v >= 0)
      throw Error("marching_tets_backward", "vertex " + std::to_string(v),
                  "its edge is not a crossing edge of these values (not the extraction's grid or values?)");
  tbb::parallel_sort(contrib.begin(), contrib.end(), [](const Contrib& x, const Contrib& y) {
    return x.node != y.node ? x.node < y.node : x.seq < y.seq;
  });
  SparseNodeGradT<S> out;
  for (std::size_t q = 0; q < contrib.size();) {
    const int64_t node = contrib[q].node;
    double sum = 0;
    for (; q < contrib.size() && contrib[q].node == node; ++q) sum += contrib[q].g;
    out.node.push_back(node);
    out.grad.push_back(S(sum));
  }
  return out;
}

}  // namespace

template <class S>
SparseNodeGradT<S> marching_tets_backward(const RegularGrid& g, const S* values, std::type_identity_t<S> s,
                                          const MarchingTetsResultT<S>& r, const Tensor<S>& dL_dV) {
  validate_grid(g);
  return backward<S>(g.num_nodes(), values, s, r, dL_dV, [&g](int64_t node) { return g.node(node); });
}

template <class S>
SparseNodeGradT<S> marching_tets_backward(const TetMesh& tm, const S* values, std::type_identity_t<S> s,
                                          const MarchingTetsResultT<S>& r, const Tensor<S>& dL_dV) {
  return backward<S>(tm.nodes.rows(), values, s, r, dL_dV,
                     [&tm](int64_t node) { return Eigen::Vector3f(tm.nodes.row(node).transpose()); });
}

#define MNEU_MARCHING_TETS_INSTANTIATE(S)                                                                   \
  template MarchingTetsResultT<S> marching_tets<S>(const RegularGrid&, const S*, S);                        \
  template MarchingTetsResultT<S> marching_tets<S>(const TetMesh&, const S*, S);                            \
  template SparseNodeGradT<S> marching_tets_backward<S>(const RegularGrid&, const S*, S,                    \
                                                        const MarchingTetsResultT<S>&, const Tensor<S>&);   \
  template SparseNodeGradT<S> marching_tets_backward<S>(const TetMesh&, const S*, S,                        \
                                                        const MarchingTetsResultT<S>&, const Tensor<S>&);
MNEU_MARCHING_TETS_INSTANTIATE(float)
MNEU_MARCHING_TETS_INSTANTIATE(double)
#undef MNEU_MARCHING_TETS_INSTANTIATE

}  // namespace mneu
