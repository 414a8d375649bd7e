// extract/highres.cpp: slab-by-slab marching tetrahedra on the active coarse cells (see highres.hpp).
#include <mneu/extract/highres.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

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
  const std::int64_t nn = std::int64_t(n) * n;
  auto fine = [n](std::int64_t i, std::int64_t j, std::int64_t k) { return (i * n + j) * n + k; };

  // 1. Coarse nodes: 0, step, 2 step, ..., n - 1 along each axis.
  std::vector<int> cc;
  for (int i = 0; i < n - 1; i += step) cc.push_back(i);
  cc.push_back(n - 1);
  const int C = int(cc.size());
  HighresStats st;
  st.coarse_step = step;
  std::vector<float> cv(std::size_t(C) * C * C);
  {
    std::vector<std::int64_t> idx;
    idx.reserve(std::min<std::size_t>(cv.size(), kSdfChunk));
    // In batches, so that the index list stays one batch long.
    for (std::size_t b = 0; b < cv.size(); b += kSdfChunk) {
      const std::size_t e = std::min(cv.size(), b + kSdfChunk);
      idx.clear();
      for (std::size_t t = b; t < e; ++t) {
        const std::size_t a = t / (std::size_t(C) * C), bb = (t / std::size_t(C)) % std::size_t(C), c = t % std::size_t(C);
        idx.push_back(fine(cc[a], cc[bb], cc[c]));
      }
      eval_nodes(sdf, g, idx, cv.data() + b);
    }
  }
  st.coarse_nodes = std::int64_t(cv.size());
  auto cval = [&](int a, int b, int c) { return cv[(std::size_t(a) * C + b) * C + c]; };
  const Eigen::Vector3f cell = (g.bmax - g.bmin) / float(n - 1);

  // Per slab: node values of layers x = i0 .. i1 (at most step + 1 layers of n^2), and whether known.
  const std::size_t layer = std::size_t(nn);
  std::vector<float> vals(std::size_t(step + 1) * layer);
  std::vector<std::uint8_t> known(vals.size(), 0);

  // The output so far: vertices by global key (ascending), and triangles as global keys.
  std::vector<std::int64_t> keys;
  std::vector<float> pos, wts;  // 3 per vertex; 1 per vertex
  std::vector<std::int64_t> pend_keys;  // keys with lower node on the slab's far face (x = i1)
  std::vector<float> pend_pos, pend_w;
  std::vector<std::int64_t> tri;  // 3 keys per triangle

  // Direction (4 dx + 2 dy + dz) of the edge from node ga to node gb.
  auto edge_key = [&](std::int64_t ga, std::int64_t gb) {
    const std::int64_t d = gb - ga;
    const int dx = d >= nn ? 1 : 0;
    const std::int64_t r = d - dx * nn;
    const int dy = r >= n ? 1 : 0;
    const int dz = int(r - dy * n);
    return ga * 7 + (4 * dx + 2 * dy + dz) - 1;
  };

  std::vector<std::pair<int, int>> active;
  std::vector<std::int64_t> queue;
  std::vector<float> qvals;
  for (int a = 0; a + 1 < C; ++a) {
    if (opt.progress && a > 0) opt.progress(a, C - 1);
    const int i0 = cc[a], i1 = cc[a + 1], L = i1 - i0 + 1;
    ++st.slabs;
    // Carry the last layer of the previous slab (x = i0) to layer 0; clear the rest.
    if (a > 0) {
      const int prevL = cc[a] - cc[a - 1] + 1;
      std::copy_n(vals.begin() + std::ptrdiff_t(std::size_t(prevL - 1) * layer), layer, vals.begin());
      std::copy_n(known.begin() + std::ptrdiff_t(std::size_t(prevL - 1) * layer), layer, known.begin());
      std::fill(known.begin() + std::ptrdiff_t(layer), known.begin() + std::ptrdiff_t(std::size_t(L) * layer), 0);
    } else {
      std::fill(known.begin(), known.begin() + std::ptrdiff_t(std::size_t(L) * layer), 0);
    }
    // 2. Active cells of this slab (the banded evaluation's rule and arithmetic).
    active.clear();
    for (int b = 0; b + 1 < C; ++b)
      for (int c = 0; c + 1 < C; ++c) {
        const float diag = (cell.cwiseProduct(Eigen::Vector3f(float(cc[a + 1] - cc[a]), float(cc[b + 1] - cc[b]),
                                                              float(cc[c + 1] - cc[c]))))
                               .norm();
        float mn = 1e30f;
        int npos = 0, nneg = 0;
        for (int q = 0; q < 8; ++q) {
          const float v = cval(a + (q >> 2 & 1), b + (q >> 1 & 1), c + (q & 1)) - s;
          mn = std::min(mn, std::abs(v));
          (v > 0 ? npos : nneg)++;
        }
        ++st.cells;
        if ((npos && nneg) || mn < opt.band * diag) active.emplace_back(b, c);
      }
    st.active_cells += std::int64_t(active.size());
    if (active.empty()) continue;
    // 3. Fine nodes of the active cells not known yet, cell by cell.
    queue.clear();
    for (const auto& [b, c] : active)
      for (int i = i0; i <= i1; ++i)
        for (int j = cc[b]; j <= cc[b + 1]; ++j)
          for (int k = cc[c]; k <= cc[c + 1]; ++k) {
            const std::size_t l = std::size_t(i - i0) * layer + std::size_t(j) * n + std::size_t(k);
            if (!known[l]) {
              known[l] = 1;
              queue.push_back(fine(i, j, k));
            }
          }
    qvals.resize(queue.size());
    eval_nodes(sdf, g, queue, qvals.data());
    for (std::size_t t = 0; t < queue.size(); ++t) vals[std::size_t(queue[t] - std::int64_t(i0) * nn)] = qvals[t];
    st.fine_evaluated += std::int64_t(queue.size());
    st.peak_slab_nodes = std::max<std::int64_t>(st.peak_slab_nodes, std::int64_t(queue.size()));
    // Fine cubes with a sign change, per chunk of active cells, joined in chunk order, then sorted.
    const std::size_t nch = num_chunks(active.size(), kCellsPerChunk);
    std::vector<std::vector<std::int64_t>> found(nch);
    parallel_chunks(active.size(), kCellsPerChunk, [&](std::size_t c0, std::size_t c1, std::size_t ch) {
      for (std::size_t t = c0; t < c1; ++t) {
        const auto [b, c] = active[t];
        for (int i = i0; i < i1; ++i)
          for (int j = cc[b]; j < cc[b + 1]; ++j)
            for (int k = cc[c]; k < cc[c + 1]; ++k) {
              const std::size_t l = std::size_t(i - i0) * layer + std::size_t(j) * n + std::size_t(k);
              unsigned mask = 0;
              for (int q = 0; q < 8; ++q) {
                const std::size_t lq = l + std::size_t((q >> 2) & 1) * layer + std::size_t((q >> 1) & 1) * n + std::size_t(q & 1);
                mask |= unsigned(outside(vals[lq], s)) << q;
              }
              if (mask != 0 && mask != 0xFF) found[ch].push_back(fine(i, j, k));
            }
      }
    });
    std::vector<std::int64_t> cubes;
    for (const auto& f : found) cubes.insert(cubes.end(), f.begin(), f.end());
    found.clear();
    std::sort(cubes.begin(), cubes.end());
    st.mixed_cubes += std::int64_t(cubes.size());
    // The slab's TetMesh: the corners of its mixed cubes (sorted global indices), Kuhn tets cube by cube.
    std::vector<std::int64_t> glob;
    glob.reserve(cubes.size() * 8);
    std::int64_t off[8];
    for (int q = 0; q < 8; ++q) off[q] = ((q >> 2) & 1) * nn + ((q >> 1) & 1) * std::int64_t(n) + (q & 1);
    for (std::int64_t cube : cubes)
      for (int q = 0; q < 8; ++q) glob.push_back(cube + off[q]);
    std::sort(glob.begin(), glob.end());
    glob.erase(std::unique(glob.begin(), glob.end()), glob.end());
    TetMesh tm;
    tm.nodes.resize(Eigen::Index(glob.size()), 3);
    std::vector<float> lv(glob.size());
    for (std::size_t l = 0; l < glob.size(); ++l) {
      const Eigen::Vector3f p = g.node(glob[l]);
      tm.nodes(Eigen::Index(l), 0) = p[0];
      tm.nodes(Eigen::Index(l), 1) = p[1];
      tm.nodes(Eigen::Index(l), 2) = p[2];
      lv[l] = vals[std::size_t(glob[l] - std::int64_t(i0) * nn)];
    }
    tm.tets.resize(Eigen::Index(cubes.size() * 6), 4);
    for (std::size_t u = 0; u < cubes.size(); ++u) {
      std::int32_t corner[8];
      for (int q = 0; q < 8; ++q)
        corner[q] = std::int32_t(std::lower_bound(glob.begin(), glob.end(), cubes[u] + off[q]) - glob.begin());
      for (int t = 0; t < 6; ++t)
        for (int q = 0; q < 4; ++q) tm.tets(Eigen::Index(u * 6 + t), q) = corner[kKuhnTets[t][q]];
    }
    cubes.clear();
    cubes.shrink_to_fit();
    const MarchingTetsResult r = marching_tets(tm, lv.data(), s);
    // 4. Global keys of the slab's vertices (ascending, as the local (a, b) order is), split by the x of
    // their lower node: x = i0 merges with the previous slab's pending ones, x = i1 becomes pending.
    const std::int64_t nv = r.V.rows();
    std::vector<std::int64_t> vkey(static_cast<std::size_t>(nv));
    for (std::int64_t v = 0; v < nv; ++v) vkey[std::size_t(v)] = edge_key(glob[std::size_t(r.edge(v, 0))], glob[std::size_t(r.edge(v, 1))]);
    const bool last = a + 2 == C;
    const std::int64_t lo_end = (std::int64_t(i0) + 1) * nn * 7, hi_begin = std::int64_t(i1) * nn * 7;
    std::size_t v = 0;
    // Merge (pending of previous slab) with this slab's x = i0 keys.
    {
      std::size_t p = 0;
      while (p < pend_keys.size() || (v < std::size_t(nv) && vkey[v] < lo_end)) {
        const bool take_p = p < pend_keys.size() && !(v < std::size_t(nv) && vkey[v] < lo_end && vkey[v] < pend_keys[p]);
        if (take_p) {
          keys.push_back(pend_keys[p]);
          pos.insert(pos.end(), pend_pos.begin() + std::ptrdiff_t(3 * p), pend_pos.begin() + std::ptrdiff_t(3 * p + 3));
          wts.push_back(pend_w[p]);
          if (v < std::size_t(nv) && vkey[v] == pend_keys[p]) ++v;  // the same edge: one vertex
          ++p;
        } else {
          keys.push_back(vkey[v]);
          for (int q = 0; q < 3; ++q) pos.push_back(r.V(Eigen::Index(v), q));
          wts.push_back(r.w[Eigen::Index(v)]);
          ++v;
        }
      }
    }
    pend_keys.clear();
    pend_pos.clear();
    pend_w.clear();
    for (; v < std::size_t(nv); ++v) {
      if (!last && vkey[v] >= hi_begin) {
        pend_keys.push_back(vkey[v]);
        for (int q = 0; q < 3; ++q) pend_pos.push_back(r.V(Eigen::Index(v), q));
        pend_w.push_back(r.w[Eigen::Index(v)]);
      } else {
        keys.push_back(vkey[v]);
        for (int q = 0; q < 3; ++q) pos.push_back(r.V(Eigen::Index(v), q));
        wts.push_back(r.w[Eigen::Index(v)]);
      }
    }
    for (Eigen::Index f = 0; f < r.F.rows(); ++f)
      for (int q = 0; q < 3; ++q) tri.push_back(vkey[std::size_t(r.F(f, q))]);
  }
  // Pending keys left after the last active slab (when the last slabs were inactive).
  for (std::size_t p = 0; p < pend_keys.size(); ++p) {
    keys.push_back(pend_keys[p]);
    pos.insert(pos.end(), pend_pos.begin() + std::ptrdiff_t(3 * p), pend_pos.begin() + std::ptrdiff_t(3 * p + 3));
    wts.push_back(pend_w[p]);
  }
  const std::int64_t nv = std::int64_t(keys.size());
  if (nv > std::numeric_limits<std::int32_t>::max())
    throw Error("extract_highres", "vertices", std::to_string(nv) + " vertices do not fit int32 face indices");
  MarchingTetsResult out;
  out.V.resize(nv, 3);
  out.edge.resize(nv, 2);
  out.w.resize(nv);
  for (std::int64_t v = 0; v < nv; ++v) {
    for (int q = 0; q < 3; ++q) out.V(v, q) = pos[std::size_t(3 * v + q)];
    const std::int64_t na = keys[std::size_t(v)] / 7;
    const int dir = int(keys[std::size_t(v)] % 7) + 1;
    out.edge(v, 0) = na;
    out.edge(v, 1) = na + g.corner_offset(dir);
    out.w[v] = wts[std::size_t(v)];
  }
  pos.clear();
  pos.shrink_to_fit();
  const std::int64_t nf = std::int64_t(tri.size() / 3);
  out.F.resize(nf, 3);
  std::vector<char> missing(num_chunks(std::size_t(nf), 1 << 16), 0);
  parallel_chunks(std::size_t(nf), 1 << 16, [&](std::size_t b, std::size_t e, std::size_t ch) {
    for (std::size_t f = b; f < e; ++f)
      for (int q = 0; q < 3; ++q) {
        const std::int64_t key = tri[3 * f + std::size_t(q)];
        const auto it = std::lower_bound(keys.begin(), keys.end(), key);
        if (it == keys.end() || *it != key) {
          missing[ch] = 1;
          return;
        }
        out.F(Eigen::Index(f), q) = std::int32_t(it - keys.begin());
      }
  });
  for (char m : missing)
    if (m) throw Error("extract_highres", "", "internal: a triangle's edge has no vertex (slab merge broken)");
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
