// field/frozen_density.cpp: cached rays for colour editing. The per-sample equations repeat those of
// field/render.cpp (render_rays) line for line, so that with min_weight = 0 the cached colour equals the
// renderer's to rounding; tests/mesh/test_frozen_density.cpp holds the two together.
#include <mneu/field/frozen_density.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/ray_samples.hpp>
#include <mneu/field/render_core.hpp>
#include <mneu/field/shading.hpp>
#include <mneu/field/surface_bound.hpp>

namespace mneu {

using Eigen::Index;

namespace {

struct ChunkOut {
  std::vector<Index> sample;  // inner sample row (r * S + k) of each kept sample
  std::vector<Index> count;   // kept per ray
  std::vector<float> w;
  Tensorf pts, nrm, dirs, feat;  // the kept samples' rows
  Tensorf constant_rgb, dropped, depth, weight_sum;
  std::int64_t total = 0;
  std::int64_t placement_sdf = 0, shading_sdf = 0;
  void size_samples(Index K, Index F) {  // the kept samples' rows
    pts.resize(K, 3);
    nrm.resize(K, 3);
    dirs.resize(K, 3);
    feat.resize(K, F);
  }
};

// Splits one shaded chunk into kept colour-network samples and everything frozen (see the header).
void keep_samples(const ShadedChunk& c, bool white, float min_weight, float budget, ChunkOut& co) {
  co.constant_rgb = Tensorf::Zero(c.R, 3);
  co.dropped = Tensorf::Zero(c.R, 1);
  co.depth.resize(c.R, 1);
  co.weight_sum.resize(c.R, 1);
  co.count.assign(std::size_t(c.R), 0);
  std::vector<std::pair<float, Index>> cand;  // (weight, column) of the ray's candidates
  std::vector<char> gone(std::size_t(c.St));
  for (Index r = 0; r < c.R; ++r) {
    cand.clear();
    float ws = 0.f, depth = 0.f, drop = 0.f;
    Eigen::Vector3f rgb = Eigen::Vector3f::Zero();
    const Index end = c.end[std::size_t(r)];
    for (Index k = 0; k < c.St; ++k) {
      const std::size_t q = std::size_t(r * c.St + k);
      if (c.network[q]) ++co.total;
      if (k >= end) continue;
      const float w = c.weight(r, k);
      ws += w;
      depth += w * c.zmid(r, k);
      // Without a background NeRF the renderer colours every inner sample by the colour network, inside
      // the unit sphere or not; with one, samples outside it take the background's colour.
      if (!c.network[q]) {
        for (int ch = 0; ch < 3; ++ch) rgb[ch] += w * c.colour(Index(q), ch);
      } else if (c.state[q] == 1 && w >= min_weight && w > 0.f) {
        cand.emplace_back(w, k);
      } else {
        drop += w;
      }
    }
    if (end < c.St) drop += c.transmittance(r, 0);
    // The budget: the lightest candidates go while the ray's dropped mass stays within it.
    std::fill(gone.begin(), gone.end(), char(0));
    if (budget > 0.f) {
      std::vector<std::pair<float, Index>> light = cand;
      std::sort(light.begin(), light.end());
      for (const auto& [w, k] : light) {
        if (drop + w > budget) break;
        drop += w;
        gone[std::size_t(k)] = 1;
      }
    }
    for (const auto& [w, k] : cand) {
      if (gone[std::size_t(k)]) continue;
      co.sample.push_back(r * c.S + k);
      co.w.push_back(w);
      ++co.count[std::size_t(r)];
    }
    if (white) rgb.array() += 1.f - ws;
    for (int ch = 0; ch < 3; ++ch) co.constant_rgb(r, ch) = rgb[ch];
    co.dropped(r, 0) = drop;
    co.depth(r, 0) = depth;
    co.weight_sum(r, 0) = ws;
  }
  const Index K = Index(co.sample.size());
  co.size_samples(K, c.feature.cols());
  for (Index j = 0; j < K; ++j) {
    const Index i = co.sample[std::size_t(j)];
    co.pts.row(j) = c.points.row(i);
    co.nrm.row(j) = c.gradient.row(i);
    co.dirs.row(j) = c.dirs.row(i);
    co.feat.row(j) = c.feature.row(i);
  }
}

// One chunk's ChunkOut from those of its placement's parts (sampling::place_parts), in the chunk's ray
// order: part p's ray i is the chunk's ray parts[p].rows[i].
ChunkOut merge_parts(std::vector<ChunkOut>& outs, const std::vector<sampling::PlacedPart>& parts, Index R) {
  bool in_order = outs.size() == 1;  // one part may still hold the chunk's rays in another order
  for (std::size_t i = 0; in_order && i < parts[0].rows.size(); ++i) in_order = parts[0].rows[i] == Index(i);
  if (in_order) return std::move(outs[0]);
  std::vector<std::pair<std::size_t, Index>> at(static_cast<std::size_t>(R));  // (part, its ray) of each chunk ray
  std::vector<std::vector<Index>> first(outs.size());              // per part, each ray's first kept sample
  ChunkOut m;
  Index K = 0, F = 0;
  for (std::size_t p = 0; p < outs.size(); ++p) {
    for (std::size_t i = 0; i < parts[p].rows.size(); ++i) at[std::size_t(parts[p].rows[i])] = {p, Index(i)};
    first[p].assign(outs[p].count.size(), 0);
    for (std::size_t i = 1; i < outs[p].count.size(); ++i) first[p][i] = first[p][i - 1] + outs[p].count[i - 1];
    K += Index(outs[p].w.size());
    F = std::max<Index>(F, outs[p].feat.cols());
    m.total += outs[p].total;
    m.placement_sdf += outs[p].placement_sdf;
    m.shading_sdf += outs[p].shading_sdf;
  }
  m.count.assign(std::size_t(R), 0);
  m.w.reserve(std::size_t(K));
  m.size_samples(K, F);
  m.constant_rgb.resize(R, 3);
  m.dropped.resize(R, 1);
  m.depth.resize(R, 1);
  m.weight_sum.resize(R, 1);
  Index k = 0;
  for (Index r = 0; r < R; ++r) {
    const auto [p, i] = at[std::size_t(r)];
    const ChunkOut& c = outs[p];
    const Index n = c.count[std::size_t(i)], f0 = first[p][std::size_t(i)];
    m.count[std::size_t(r)] = n;
    for (Index j = 0; j < n; ++j) m.w.push_back(c.w[std::size_t(f0 + j)]);
    if (n > 0) {
      m.pts.middleRows(k, n) = c.pts.middleRows(f0, n);
      m.nrm.middleRows(k, n) = c.nrm.middleRows(f0, n);
      m.dirs.middleRows(k, n) = c.dirs.middleRows(f0, n);
      if (c.feat.cols() == F) m.feat.middleRows(k, n) = c.feat.middleRows(f0, n);
    }
    k += n;
    m.constant_rgb.row(r) = c.constant_rgb.row(i);
    m.dropped(r, 0) = c.dropped(i, 0);
    m.depth(r, 0) = c.depth(i, 0);
    m.weight_sum(r, 0) = c.weight_sum(i, 0);
  }
  outs.clear();
  return m;
}

// Copies one chunk's kept samples and frozen values into rows k.. (samples) and r.. (rays) of fr, then
// releases the chunk.
void copy_chunk(ChunkOut& co, Index k, Index r, Index F, FrozenRays& fr) {
  const Index n = Index(co.w.size()), R = co.constant_rgb.rows();
  for (Index i = 0, o = k; i < R; o += co.count[std::size_t(i)], ++i) fr.offset[std::size_t(r + i)] = o;
  if (n > 0) {
    fr.points.middleRows(k, n) = co.pts;
    fr.normals.middleRows(k, n) = co.nrm;
    fr.dirs.middleRows(k, n) = co.dirs;
    if (co.feat.cols() == F) fr.features.middleRows(k, n) = co.feat;
    for (Index j = 0; j < n; ++j) fr.weights(k + j, 0) = co.w[std::size_t(j)];
  }
  fr.constant_rgb.middleRows(r, R) = co.constant_rgb;
  fr.dropped.middleRows(r, R) = co.dropped;
  fr.depth.middleRows(r, R) = co.depth;
  fr.weight_sum.middleRows(r, R) = co.weight_sum;
  co = ChunkOut{};
}

// The chunks' kept samples and frozen values, in ray order, as one cache. Each chunk's first kept sample
// and first ray are known beforehand, so the chunks are copied in parallel (the features are
// K x d_feature: a serial copy was a large part of the fast sampler's cache at 2 threads).
FrozenRays merge_chunks(std::vector<ChunkOut>& outs, Index N) {
  FrozenRays fr;
  fr.n_rays = N;
  std::vector<Index> k0(outs.size() + 1, 0), r0(outs.size() + 1, 0);
  Index F = 0;
  for (std::size_t c = 0; c < outs.size(); ++c) {
    k0[c + 1] = k0[c] + Index(outs[c].w.size());
    r0[c + 1] = r0[c] + outs[c].constant_rgb.rows();
    F = std::max<Index>(F, outs[c].feat.cols());
    fr.total_samples += outs[c].total;
    fr.placement_sdf += outs[c].placement_sdf;
    fr.shading_sdf += outs[c].shading_sdf;
  }
  const Index K = k0.back();
  fr.points.resize(K, 3);
  fr.normals.resize(K, 3);
  fr.dirs.resize(K, 3);
  fr.features.resize(K, F);
  fr.weights.resize(K, 1);
  fr.constant_rgb.resize(N, 3);
  fr.dropped.resize(N, 1);
  fr.depth.resize(N, 1);
  fr.weight_sum.resize(N, 1);
  fr.offset.assign(std::size_t(N) + 1, K);
  // In groups of chunks (8, or two a thread if more); for a cache of 1 GB or more each group's memory
  // is handed back once copied: the cache's pages are touched as they are written, so the process holds
  // about one copy of it (two otherwise: 16.8 GB for 8.2 GB of features in the torch checkpoint's
  // paint, tools/bench/README.md). Below that the freed pages stay for the heap to reuse: handing them
  // back costs page faults when the next allocations touch them again (5 % of `bench render`'s
  // back-to-back caches of ~0.5 GB).
  const std::size_t group = std::max<std::size_t>(8, 2 * std::size_t(std::max(current_threads(), 1)));
  const bool hand_back = 4.0 * double(K) * double(F + 10) >= double(std::size_t(1) << 30);
  for (std::size_t g0 = 0; g0 < outs.size(); g0 += group) {
    parallel_chunks(std::min(group, outs.size() - g0), 1, [&](std::size_t i, std::size_t, std::size_t) {
      copy_chunk(outs[g0 + i], k0[g0 + i], r0[g0 + i], F, fr);
    });
    if (hand_back) release_free_memory();
  }
  return fr;
}

}  // namespace

FrozenRays freeze_rays(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt_in, float min_weight,
                       float budget) {
  if (rays.cols() != 6) throw Error("freeze_rays: rays must be N x 6 (origin, direction)");
  for (Index r = 0; r < rays.rows(); ++r)
    if (!rays.row(r).allFinite() || !(rays.row(r).tail<3>().squaredNorm() > 0.f))
      throw Error("freeze_rays: ray " + std::to_string(r) + " is not finite or has a zero direction");
  if (!(min_weight >= 0)) throw Error("freeze_rays: min_weight must be >= 0");
  if (!(budget >= 0 && budget < 1)) throw Error("freeze_rays: budget must be in [0, 1)");
  if (opt_in.warp) throw Error("freeze_rays: a warped (bent) render cannot be cached; the colour edit works on the unwarped field");
  RenderOptions opt = opt_in;
  opt.perturb = false;
  const Index N = rays.rows();
  const int n_out = resolved_outside(model, opt);
  // The samples are those the renderer with the same options places: NeuS's distances with the exact
  // sampler or with grid_placement = false, the bound's interpolated grid otherwise (the fast default).
  // Given those samples, the fast sampler drops only samples the cache would drop too: a provably empty one weighs at most
  // the empty alpha (1e-5) times a transmittance <= 1.0001, and past the termination every remaining one
  // is lighter than min_weight; the others are weighed with alphas from the placement's SDF values and
  // those of weight >= min_weight evaluated (their alphas then exact), or, with a budget, the heaviest
  // of them until the weight left is at most the budget. So it prunes only when min_weight is above the
  // empty weight or a budget is given.
  std::shared_ptr<const SurfaceBound> bound;
  ShadingOptions so;
  so.colours = false;
  if (opt.sampler == Sampler::fast && (min_weight > 1.001f * neus::empty_alpha() || budget > 0.f)) {
    bound = cached_bound(model, opt.bound);
    so.prune = true;
    so.bound = bound.get();
    so.termination = std::min(opt.termination, std::max(min_weight, budget));
    so.refine_min_weight = min_weight;
    so.refine_budget = budget;
  }
  const std::size_t chunk = std::size_t(std::max(opt.chunk_rays, 1));
  std::vector<ChunkOut> outs(num_chunks(std::size_t(N), chunk));
  parallel_chunks(std::size_t(N), chunk, opt.progress, [&](std::size_t b0, std::size_t e0, std::size_t ci) {
    const Tensorf rc = rays.middleRows(Index(b0), Index(e0 - b0));
    const std::vector<sampling::PlacedPart> parts = sampling::place_parts(model, rc, opt, n_out, so.bound, 0, ci);
    std::vector<ChunkOut> po(parts.size());
    for (std::size_t p = 0; p < parts.size(); ++p) {
      const ShadedChunk sc = shade(model, ray::rows_of(rc, parts[p].rows), parts[p].rs, opt, so);
      keep_samples(sc, opt.white_background, min_weight, budget, po[p]);
      po[p].placement_sdf = parts[p].rs.evaluated + sc.placement_evaluations;
      po[p].shading_sdf = sc.sdf_evaluations;
    }
    outs[ci] = merge_parts(po, parts, rc.rows());
  });
  return merge_chunks(outs, N);
}

Tensorf frozen_colour_infer(const NeusModel& model, const FrozenRays& fr) {
  Tensorf out = fr.constant_rgb;
  if (fr.kept() == 0) return out;
  const Tensorf c = model.color_infer(fr.points, fr.normals, fr.dirs, fr.features);
  for (Index r = 0; r < fr.n_rays; ++r)
    for (Index j = fr.offset[std::size_t(r)]; j < fr.offset[std::size_t(r) + 1]; ++j)
      out.row(r) += fr.weights(j, 0) * c.row(j);
  return out;
}

ad::Var<float> frozen_colour(const NeusModel& model, const FrozenRays& fr, const std::vector<Index>& ray_ids_in) {
  using namespace ad;
  std::vector<Index> all;
  if (ray_ids_in.empty()) {
    all.resize(std::size_t(fr.n_rays));
    std::iota(all.begin(), all.end(), Index(0));
  }
  const std::vector<Index>& ids = ray_ids_in.empty() ? all : ray_ids_in;
  const Index B = Index(ids.size());
  Index K = 0;
  for (Index r : ids) {
    if (r < 0 || r >= fr.n_rays) throw Error("frozen_colour: ray index " + std::to_string(r) + " out of range");
    K += fr.offset[std::size_t(r) + 1] - fr.offset[std::size_t(r)];
  }
  Tensorf base(B, 3);
  for (Index b = 0; b < B; ++b) base.row(b) = fr.constant_rgb.row(ids[std::size_t(b)]);
  if (K == 0) return constant(base);
  Tensorf p(K, 3), n(K, 3), d(K, 3), f(K, fr.features.cols()), w(K, 3);
  std::vector<Index> to(static_cast<std::size_t>(K));
  Index j = 0;
  for (Index b = 0; b < B; ++b) {
    const Index r = ids[std::size_t(b)];
    for (Index s = fr.offset[std::size_t(r)]; s < fr.offset[std::size_t(r) + 1]; ++s, ++j) {
      p.row(j) = fr.points.row(s);
      n.row(j) = fr.normals.row(s);
      d.row(j) = fr.dirs.row(s);
      f.row(j) = fr.features.row(s);
      w.row(j).setConstant(fr.weights(s, 0));
      to[std::size_t(j)] = b;
    }
  }
  const Var<float> c = model.color_forward(constant(p), constant(n), constant(d), constant(f));  // K x 3
  return add(scatter_add_rows(mul(c, constant(w)), to, B), constant(base));
}

}  // namespace mneu
