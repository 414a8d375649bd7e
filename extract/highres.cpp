// extract/highres.cpp: slab-by-slab marching tetrahedra on the active coarse cells (see highres.hpp).
#include <mneu/extract/highres.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/extract/coarse_cells.hpp>

namespace mneu {

namespace {
constexpr std::size_t kSdfChunk = 1 << 18;   // points per sdf call (each call is itself parallel)
constexpr std::size_t kCellsPerChunk = 64;   // active cells per task when looking for mixed cubes

inline bool outside(float v, float s) { return v - s > 0.f; }  // marching_tets.hpp's sign rule

// Evaluates the nodes listed in idx (global fine indices) in fixed batches, writing out[t] for idx[t].
void eval_nodes(const SdfBatchFn& sdf, const RegularGrid& g, const std::vector<std::int64_t>& idx, float* out) {
  Tensorf pts;
  for (std::size_t b = 0; b < idx.size(); b += kSdfChunk) {
    const std::size_t e = std::min(idx.size(), b + kSdfChunk);
    pts.resize(Eigen::Index(e - b), 3);
    parallel_chunks(e - b, 8192, [&](std::size_t p0, std::size_t p1, std::size_t) {
      for (std::size_t t = p0; t < p1; ++t) {
        const Eigen::Vector3f p = g.node(idx[b + t]);
        pts(Eigen::Index(t), 0) = p[0];
        pts(Eigen::Index(t), 1) = p[1];
        pts(Eigen::Index(t), 2) = p[2];
      }
    });
    sdf(pts, out + b);
  }
}

// The coarse grid: fine node indices 0, step, 2 step, ..., n - 1 along each axis, and the sdf there.
struct CoarseGrid {
  std::vector<int> cc;   // fine index of each coarse node along an axis
  int C = 0;             // coarse nodes per axis
  std::vector<float> v;  // C^3 values, (a, b, c) row-major
  float at(int a, int b, int c) const { return v[(std::size_t(a) * C + b) * C + c]; }
};

std::int64_t fine_index(int n, std::int64_t i, std::int64_t j, std::int64_t k) { return (i * n + j) * n + k; }

CoarseGrid evaluate_coarse(const SdfBatchFn& sdf, const RegularGrid& g, int step) {
  const int n = g.n;
  CoarseGrid cg;
  cg.cc = coarse_axis(n, step);
  cg.C = int(cg.cc.size());
  const std::size_t C = std::size_t(cg.C);
  cg.v.resize(C * C * C);
  std::vector<std::int64_t> idx;
  idx.reserve(std::min<std::size_t>(cg.v.size(), kSdfChunk));
  // In batches, so that the index list stays one batch long.
  for (std::size_t b = 0; b < cg.v.size(); b += kSdfChunk) {
    const std::size_t e = std::min(cg.v.size(), b + kSdfChunk);
    idx.clear();
    for (std::size_t t = b; t < e; ++t)
      idx.push_back(fine_index(n, cg.cc[t / (C * C)], cg.cc[(t / C) % C], cg.cc[t % C]));
    eval_nodes(sdf, g, idx, cg.v.data() + b);
  }
  return cg;
}

// Active cells (b, c) of coarse slab a: corners' signs differ or some |sdf - s| < band * diagonal (the
// banded evaluation's rule and arithmetic).
void find_active_cells(const CoarseGrid& cg, int a, const Eigen::Vector3f& cell, float s, float band,
                       std::vector<std::pair<int, int>>& active, HighresStats& st) {
  active.clear();
  for (int b = 0; b + 1 < cg.C; ++b)
    for (int c = 0; c + 1 < cg.C; ++c) {
      ++st.cells;
      if (coarse_cell_active(cg.cc, a, b, c, cell, band,
                             [&](int q) { return cg.at(a + (q >> 2 & 1), b + (q >> 1 & 1), c + (q & 1)) - s; }))
        active.emplace_back(b, c);
    }
  st.active_cells += std::int64_t(active.size());
}

// One x-slab of the fine grid: node layers x = i0 .. i1 (at most step + 1 layers of n^2), their values
// and whether each is known yet.
struct Slab {
  int n = 0, i0 = 0, i1 = 0;
  std::size_t layer = 0;  // n^2
  std::vector<float> vals;
  std::vector<std::uint8_t> known;

  Slab(int n_, int step) : n(n_), layer(std::size_t(std::int64_t(n_) * n_)) {
    vals.resize(std::size_t(step + 1) * layer);
    known.assign(vals.size(), 0);
  }
  std::size_t local(int i, int j, int k) const {
    return std::size_t(i - i0) * layer + std::size_t(j) * n + std::size_t(k);
  }
  std::size_t local(std::int64_t global) const { return std::size_t(global - std::int64_t(i0) * std::int64_t(layer)); }

  // Moves on to layers [i0, i1]: carries the previous slab's last layer (x = i0) to layer 0, clears the rest.
  void advance(int new_i0, int new_i1, bool first) {
    const int L = new_i1 - new_i0 + 1;
    if (!first) {
      const int prevL = i1 - i0 + 1;
      std::copy_n(vals.begin() + std::ptrdiff_t(std::size_t(prevL - 1) * layer), layer, vals.begin());
      std::copy_n(known.begin() + std::ptrdiff_t(std::size_t(prevL - 1) * layer), layer, known.begin());
      std::fill(known.begin() + std::ptrdiff_t(layer), known.begin() + std::ptrdiff_t(std::size_t(L) * layer), 0);
    } else {
      std::fill(known.begin(), known.begin() + std::ptrdiff_t(std::size_t(L) * layer), 0);
    }
    i0 = new_i0;
    i1 = new_i1;
  }
};

// Evaluates the fine nodes of the active cells not known yet, cell by cell.
void evaluate_active_nodes(const SdfBatchFn& sdf, const RegularGrid& g, const std::vector<int>& cc,
                           const std::vector<std::pair<int, int>>& active, Slab& slab,
                           std::vector<std::int64_t>& queue, std::vector<float>& qvals, HighresStats& st) {
  queue.clear();
  for (const auto& [b, c] : active)
    for (int i = slab.i0; i <= slab.i1; ++i)
      for (int j = cc[b]; j <= cc[b + 1]; ++j)
        for (int k = cc[c]; k <= cc[c + 1]; ++k) {
          const std::size_t l = slab.local(i, j, k);
          if (!slab.known[l]) {
            slab.known[l] = 1;
            queue.push_back(fine_index(slab.n, i, j, k));
          }
        }
  qvals.resize(queue.size());
  eval_nodes(sdf, g, queue, qvals.data());
  for (std::size_t t = 0; t < queue.size(); ++t) slab.vals[slab.local(queue[t])] = qvals[t];
  st.fine_evaluated += std::int64_t(queue.size());
  st.peak_slab_nodes = std::max<std::int64_t>(st.peak_slab_nodes, std::int64_t(queue.size()));
}

// Fine cubes with a sign change (global index of their lowest corner), per chunk of active cells, joined
// in chunk order, then sorted.
std::vector<std::int64_t> mixed_cubes(const std::vector<int>& cc, const std::vector<std::pair<int, int>>& active,
                                      const Slab& slab, float s) {
  const std::size_t nch = num_chunks(active.size(), kCellsPerChunk);
  std::vector<std::vector<std::int64_t>> found(nch);
  parallel_chunks(active.size(), kCellsPerChunk, [&](std::size_t c0, std::size_t c1, std::size_t ch) {
    for (std::size_t t = c0; t < c1; ++t) {
      const auto [b, c] = active[t];
      for (int i = slab.i0; i < slab.i1; ++i)
        for (int j = cc[b]; j < cc[b + 1]; ++j)
          for (int k = cc[c]; k < cc[c + 1]; ++k) {
            const std::size_t l = slab.local(i, j, k);
            unsigned mask = 0;
            for (int q = 0; q < 8; ++q) {
              const std::size_t lq = l + std::size_t((q >> 2) & 1) * slab.layer + std::size_t((q >> 1) & 1) * slab.n +
                                     std::size_t(q & 1);
              mask |= unsigned(outside(slab.vals[lq], s)) << q;
            }
            if (mask != 0 && mask != 0xFF) found[ch].push_back(fine_index(slab.n, i, j, k));
          }
    }
  });
  std::vector<std::int64_t> cubes;
  for (const auto& f : found) cubes.insert(cubes.end(), f.begin(), f.end());
  std::sort(cubes.begin(), cubes.end());
  return cubes;
}

// The slab's TetMesh: the corners of its mixed cubes (glob: sorted global indices; lv: their values),
// Kuhn tets cube by cube.
TetMesh slab_tet_mesh(const RegularGrid& g, const std::vector<std::int64_t>& cubes, const Slab& slab,
                      std::vector<std::int64_t>& glob, std::vector<float>& lv) {
  glob.clear();
  glob.reserve(cubes.size() * 8);
  std::int64_t off[8];
  for (int q = 0; q < 8; ++q) off[q] = g.corner_offset(q);
  for (std::int64_t cube : cubes)
    for (int q = 0; q < 8; ++q) glob.push_back(cube + off[q]);
  std::sort(glob.begin(), glob.end());
  glob.erase(std::unique(glob.begin(), glob.end()), glob.end());
  TetMesh tm;
  tm.nodes.resize(Eigen::Index(glob.size()), 3);
  lv.resize(glob.size());
  for (std::size_t l = 0; l < glob.size(); ++l) {
    const Eigen::Vector3f p = g.node(glob[l]);
    tm.nodes(Eigen::Index(l), 0) = p[0];
    tm.nodes(Eigen::Index(l), 1) = p[1];
    tm.nodes(Eigen::Index(l), 2) = p[2];
    lv[l] = slab.vals[slab.local(glob[l])];
  }
  tm.tets.resize(Eigen::Index(cubes.size() * 6), 4);
  for (std::size_t u = 0; u < cubes.size(); ++u) {
    std::int32_t corner[8];
    for (int q = 0; q < 8; ++q)
      corner[q] = std::int32_t(std::lower_bound(glob.begin(), glob.end(), cubes[u] + off[q]) - glob.begin());
    for (int t = 0; t < 6; ++t)
      for (int q = 0; q < 4; ++q) tm.tets(Eigen::Index(u * 6 + t), q) = corner[kKuhnTets[t][q]];
  }
  return tm;
}

// The output so far: vertices by global edge key (ascending), and triangles as global keys; vertices
// whose lower node lies on the current slab's far face wait as pending until the next slab is merged.
class SlabMerger {
 public:
  explicit SlabMerger(const RegularGrid& g) : n_(g.n), nn_(std::int64_t(g.n) * g.n) {}

  // Adds one slab's marching tets result (glob: its nodes' global indices).
  void add_slab(const MarchingTetsResult& r, const std::vector<std::int64_t>& glob, int i0, int i1, bool last) {
    // Global keys of the slab's vertices (ascending, as the local (a, b) order is), split by the x of
    // their lower node: x = i0 merges with the previous slab's pending ones, x = i1 becomes pending.
    const std::size_t nv = std::size_t(r.V.rows());
    std::vector<std::int64_t> vkey(nv);
    for (std::size_t v = 0; v < nv; ++v)
      vkey[v] = edge_key(glob[std::size_t(r.edge(Eigen::Index(v), 0))], glob[std::size_t(r.edge(Eigen::Index(v), 1))]);
    const std::int64_t lo_end = (std::int64_t(i0) + 1) * nn_ * 7, hi_begin = std::int64_t(i1) * nn_ * 7;
    std::size_t v = 0;
    // Merge (pending of previous slab) with this slab's x = i0 keys.
    std::size_t p = 0;
    while (p < pend_keys_.size() || (v < nv && vkey[v] < lo_end)) {
      const bool take_p = p < pend_keys_.size() && !(v < nv && vkey[v] < lo_end && vkey[v] < pend_keys_[p]);
      if (take_p) {
        take_pending(p);
        if (v < nv && vkey[v] == pend_keys_[p]) ++v;  // the same edge: one vertex
        ++p;
      } else {
        push(keys_, pos_, wts_, vkey[v], r, v);
        ++v;
      }
    }
    pend_keys_.clear();
    pend_pos_.clear();
    pend_w_.clear();
    for (; v < nv; ++v) {
      if (!last && vkey[v] >= hi_begin)
        push(pend_keys_, pend_pos_, pend_w_, vkey[v], r, v);
      else
        push(keys_, pos_, wts_, vkey[v], r, v);
    }
    for (Eigen::Index f = 0; f < r.F.rows(); ++f)
      for (int q = 0; q < 3; ++q) tri_.push_back(vkey[std::size_t(r.F(f, q))]);
  }

  // Pending keys left after the last active slab (when the last slabs were inactive), then the result.
  MarchingTetsResult finish(const RegularGrid& g) {
    for (std::size_t p = 0; p < pend_keys_.size(); ++p) take_pending(p);
    MarchingTetsResult out = vertices(g);
    out.F = faces();
    return out;
  }

 private:
  // Direction (4 dx + 2 dy + dz) of the edge from node ga to node gb.
  std::int64_t edge_key(std::int64_t ga, std::int64_t gb) const {
    const std::int64_t d = gb - ga;
    const int dx = d >= nn_ ? 1 : 0;
    const std::int64_t r = d - dx * nn_;
    const int dy = r >= n_ ? 1 : 0;
    const int dz = int(r - dy * n_);
    return ga * 7 + (4 * dx + 2 * dy + dz) - 1;
  }
  static void push(std::vector<std::int64_t>& keys, std::vector<float>& pos, std::vector<float>& wts,
                   std::int64_t key, const MarchingTetsResult& r, std::size_t v) {
    keys.push_back(key);
    for (int q = 0; q < 3; ++q) pos.push_back(r.V(Eigen::Index(v), q));
    wts.push_back(r.w[Eigen::Index(v)]);
  }
  void take_pending(std::size_t p) {
    keys_.push_back(pend_keys_[p]);
    pos_.insert(pos_.end(), pend_pos_.begin() + std::ptrdiff_t(3 * p), pend_pos_.begin() + std::ptrdiff_t(3 * p + 3));
    wts_.push_back(pend_w_[p]);
  }
  MarchingTetsResult vertices(const RegularGrid& g) {
    const std::int64_t nv = std::int64_t(keys_.size());
    if (nv > std::numeric_limits<std::int32_t>::max())
      throw Error("extract_highres", "vertices", std::to_string(nv) + " vertices do not fit int32 face indices");
    MarchingTetsResult out;
    out.V.resize(nv, 3);
    out.edge.resize(nv, 2);
    out.w.resize(nv);
    for (std::int64_t v = 0; v < nv; ++v) {
      for (int q = 0; q < 3; ++q) out.V(v, q) = pos_[std::size_t(3 * v + q)];
      const std::int64_t na = keys_[std::size_t(v)] / 7;
      const int dir = int(keys_[std::size_t(v)] % 7) + 1;
      out.edge(v, 0) = na;
      out.edge(v, 1) = na + g.corner_offset(dir);
      out.w[v] = wts_[std::size_t(v)];
    }
    pos_.clear();
    pos_.shrink_to_fit();
    return out;
  }
  // Triangles' keys to vertex indices, by binary search in the ascending keys.
  decltype(MarchingTetsResult::F) faces() const {
    const std::int64_t nf = std::int64_t(tri_.size() / 3);
    decltype(MarchingTetsResult::F) F(nf, 3);
    std::vector<char> missing(num_chunks(std::size_t(nf), 1 << 16), 0);
    parallel_chunks(std::size_t(nf), 1 << 16, [&](std::size_t b, std::size_t e, std::size_t ch) {
      for (std::size_t f = b; f < e; ++f)
        for (int q = 0; q < 3; ++q) {
          const std::int64_t key = tri_[3 * f + std::size_t(q)];
          const auto it = std::lower_bound(keys_.begin(), keys_.end(), key);
          if (it == keys_.end() || *it != key) {
            missing[ch] = 1;
            return;
          }
          F(Eigen::Index(f), q) = std::int32_t(it - keys_.begin());
        }
    });
    for (char m : missing)
      if (m) throw Error("extract_highres", "", "internal: a triangle's edge has no vertex (slab merge broken)");
    return F;
  }

  int n_;
  std::int64_t nn_;
  std::vector<std::int64_t> keys_;
  std::vector<float> pos_, wts_;        // 3 per vertex; 1 per vertex
  std::vector<std::int64_t> pend_keys_;  // keys with lower node on the slab's far face (x = i1)
  std::vector<float> pend_pos_, pend_w_;
  std::vector<std::int64_t> tri_;       // 3 keys per triangle
};
}  // namespace

int default_coarse_step(int n) { return n <= 1024 ? 4 : 8; }

MarchingTetsResult extract_highres(const SdfBatchFn& sdf, const RegularGrid& g, const HighresOptions& opt,
                                   HighresStats* stats) {
  validate_grid(g);
  const int n = g.n;
  const int step = opt.coarse_step > 0 ? opt.coarse_step : default_coarse_step(n);
  if (step > n) throw Error("extract_highres", "coarse_step", std::to_string(step) + " exceeds the grid's " + std::to_string(n) + " nodes");
  if (!(opt.band > 0.f) || !std::isfinite(opt.band)) throw Error("extract_highres", "band", "must be a positive number");
  const float s = opt.threshold;
  HighresStats st;
  st.coarse_step = step;
  // 1. Coarse nodes.
  const CoarseGrid cg = evaluate_coarse(sdf, g, step);
  st.coarse_nodes = std::int64_t(cg.v.size());
  const Eigen::Vector3f cell = (g.bmax - g.bmin) / float(n - 1);

  Slab slab(n, step);
  SlabMerger merger(g);
  std::vector<std::pair<int, int>> active;
  std::vector<std::int64_t> queue, glob;
  std::vector<float> qvals, lv;
  for (int a = 0; a + 1 < cg.C; ++a) {
    if (opt.progress && a > 0) opt.progress(a, cg.C - 1);
    slab.advance(cg.cc[a], cg.cc[a + 1], a == 0);
    ++st.slabs;
    // 2. Active cells of this slab.
    find_active_cells(cg, a, cell, s, opt.band, active, st);
    if (active.empty()) continue;
    // 3. Their fine nodes, mixed cubes and marching tets.
    evaluate_active_nodes(sdf, g, cg.cc, active, slab, queue, qvals, st);
    std::vector<std::int64_t> cubes = mixed_cubes(cg.cc, active, slab, s);
    st.mixed_cubes += std::int64_t(cubes.size());
    const TetMesh tm = slab_tet_mesh(g, cubes, slab, glob, lv);
    cubes.clear();
    cubes.shrink_to_fit();
    const MarchingTetsResult r = marching_tets(tm, lv.data(), s);
    // 4. Vertices merged across the slab faces by global edge key.
    merger.add_slab(r, glob, slab.i0, slab.i1, a + 2 == cg.C);
  }
  MarchingTetsResult out = merger.finish(g);
  if (stats) *stats = st;
  return out;
}

MarchingTetsResult extract_highres(const NeusModel& model, const RegularGrid& g, const HighresOptions& opt,
                                   HighresStats* stats) {
  const SdfBatchFn fn = [&model](const Tensorf& pts, float* out) {
    const SdfValues v = model.sdf_infer(pts, false, false);
    std::copy(v.sdf.data(), v.sdf.data() + pts.rows(), out);
  };
  return extract_highres(fn, g, opt, stats);
}

}  // namespace mneu
