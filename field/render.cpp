// field/render.cpp: NeuS's renderer (renderer.py): inference (plain tensors, parallel over ray chunks:
// placement, render_core's walk, compositing) and training (the same equations on the tape).
#include <mneu/field/render.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/ray_samples.hpp>
#include <mneu/field/render_core.hpp>
#include <mneu/field/shading.hpp>

namespace mneu {

using Eigen::Index;

namespace {

// Per ray of a shaded chunk: colour = sum of weight x colour over the resolved columns, depth = sum of
// weight x mid-sample distance, weight sum, normal = sum of weight x gradient over the inner samples
// inside the unit sphere. A column whose colour was not computed (a provably empty or a light sample
// the fast sampler did not evaluate) takes the colour of the nearest column along the ray (in distance)
// that has one: the colour along a ray varies little between neighbouring samples, so this is a far
// better estimate than none (tools/bench/README.md), and the colour error stays within the weight of
// those columns (every colour lies in [0, 1]). That weight, and the transmittance left where the walk
// stopped, are the ray's dropped weight. Ray r is written into row rows[r] of out.
void composite(const ShadedChunk& c, bool white, const std::vector<Index>& rows, RenderResult& out) {
  std::vector<Index> after(std::size_t(c.St));  // per column: the nearest coloured column at or after it (-1: none)
  for (Index r = 0; r < c.R; ++r) {
    float ws = 0.f, depth = 0.f, dropped = 0.f;
    Eigen::Vector3f rgb = Eigen::Vector3f::Zero(), nrm = Eigen::Vector3f::Zero();
    const Index end = c.end[std::size_t(r)];
    const auto coloured = [&](Index k) { return c.coloured[std::size_t(r * c.St + k)] != 0; };
    for (Index k = end - 1, next = -1; k >= 0; --k) after[std::size_t(k)] = next = coloured(k) ? k : next;
    Index before = -1;  // the nearest coloured column before k
    for (Index k = 0; k < end; ++k) {
      const std::size_t q = std::size_t(r * c.St + k);
      const float w = c.weight(r, k);
      ws += w;
      Index from = k;
      if (coloured(k)) {
        before = k;
      } else {
        dropped += w;
        const Index a = after[std::size_t(k)];
        from = a < 0 ? before : before < 0 ? a : (c.zmid(r, k) - c.zmid(r, before) <= c.zmid(r, a) - c.zmid(r, k) ? before : a);
      }
      if (from >= 0) rgb += w * c.colour.row(r * c.St + from).transpose();
      depth += w * c.zmid(r, k);
      if (k < c.S && c.state[q] == 1 && c.inside[std::size_t(r * c.S + k)])
        nrm += w * 1.f * c.gradient.row(r * c.S + k).transpose();
    }
    if (end < c.St) dropped += c.transmittance(r, 0);
    if (white) rgb.array() += 1.f - ws;
    const Index o = rows[std::size_t(r)];
    for (int ch = 0; ch < 3; ++ch) {  // (element-wise: GCC 12 warns on a 16-float packet path for row = Vector3f)
      out.rgb(o, ch) = rgb[ch];
      out.normal(o, ch) = nrm[ch];
    }
    out.depth(o, 0) = depth;
    out.weight_sum(o, 0) = ws;
    out.dropped(o, 0) = dropped;
  }
}

void add_stats(RenderStats& s, const ShadedChunk& c, const RaySamples& rs, Index network_rows, const RenderOptions& opt,
               const RenderResult& out, const std::vector<Index>& rows) {
  s.rays += c.R;
  if (rs.z.cols() < opt.n_samples + opt.n_importance) s.fewer_samples += c.R;
  s.network_placed += network_rows;
  s.placement_sdf += rs.evaluated + c.placement_evaluations;
  s.shading_sdf += c.sdf_evaluations;
  s.colour += c.colour_evaluations;
  s.background += c.background_evaluations;
  for (Index r = 0; r < c.R; ++r) {
    if (c.end[std::size_t(r)] < c.St) ++s.terminated;
    const double d = out.dropped(rows[std::size_t(r)], 0);
    s.max_dropped = std::max(s.max_dropped, d);
    s.sum_dropped += d;
  }
}

}  // namespace

namespace ray {

void check(const Tensorf& rays) {
  if (rays.cols() != 6) throw Error("render: rays must be N x 6 (origin, direction), got " + std::to_string(rays.cols()) + " columns");
  for (Index r = 0; r < rays.rows(); ++r) {
    if (!rays.row(r).allFinite()) throw Error("render: ray " + std::to_string(r) + " contains NaN or Inf");
    if (!(rays.row(r).tail<3>().squaredNorm() > 0.f)) throw Error("render: ray " + std::to_string(r) + " has a zero direction");
  }
}

Tensorf points_at(const Tensorf& rays, const Tensorf& z) {
  const Index R = z.rows(), S = z.cols();
  Tensorf p(R * S, 3);
  for (Index r = 0; r < R; ++r)
    for (Index k = 0; k < S; ++k)
      for (int c = 0; c < 3; ++c) p(r * S + k, c) = rays(r, c) + rays(r, 3 + c) * z(r, k);
  return p;
}

// z_vals_feed of renderer.py: inner and background distances merged and sorted (stable: inner first on
// ties). For rays whose sphere lies behind the origin (far < 0) the background distances come first;
// unsorted, their intervals would be negative and alpha = 1 - exp(+...) would blow up.
Tensorf background_feed(const Tensorf& z, const Tensorf& z_out) {
  const Index R = z.rows(), S = z.cols(), n = z_out.cols();
  Tensorf zz(R, S + n);
  std::vector<Index> idx(std::size_t(S + n));
  std::vector<float> all(std::size_t(S + n));
  for (Index r = 0; r < R; ++r) {
    for (Index k = 0; k < S; ++k) all[std::size_t(k)] = z(r, k);
    for (Index k = 0; k < n; ++k) all[std::size_t(S + k)] = z_out(r, k);
    std::iota(idx.begin(), idx.end(), 0);
    std::stable_sort(idx.begin(), idx.end(), [&](Index a, Index b) { return all[std::size_t(a)] < all[std::size_t(b)]; });
    for (Index k = 0; k < S + n; ++k) zz(r, k) = all[std::size_t(idx[std::size_t(k)])];
  }
  return zz;
}

void dists_and_mids(const Tensorf& z, float sample_dist, Tensorf& dist, Tensorf& mid) {
  const Index R = z.rows(), S = z.cols();
  dist.resize(R, S);
  mid.resize(R, S);
  for (Index r = 0; r < R; ++r)
    for (Index k = 0; k < S; ++k) {
      dist(r, k) = k + 1 < S ? z(r, k + 1) - z(r, k) : sample_dist;
      mid(r, k) = z(r, k) + dist(r, k) * 0.5f;
    }
}

Tensorf rows_of(const Tensorf& rays, const std::vector<Index>& rows) {
  if (Index(rows.size()) == rays.rows()) {
    bool identity = true;
    for (std::size_t i = 0; i < rows.size() && identity; ++i) identity = rows[i] == Index(i);
    if (identity) return rays;
  }
  Tensorf out(Index(rows.size()), rays.cols());
  for (std::size_t i = 0; i < rows.size(); ++i) out.row(Index(i)) = rays.row(rows[i]);
  return out;
}

Tensorf repeat_dirs(const Tensorf& rays, Index S) {
  Tensorf d(rays.rows() * S, 3);
  for (Index r = 0; r < rays.rows(); ++r)
    for (Index k = 0; k < S; ++k) d.row(r * S + k) = rays.row(r).rightCols(3);
  return d;
}

}  // namespace ray

int resolved_outside(const NeusModel& model, const RenderOptions& opt) {
  if (opt.n_outside >= 0) {
    if (opt.n_outside > 0 && !model.has_background())
      throw Error("render: n_outside > 0 needs a model with a background NeRF");
    return opt.n_outside;
  }
  return model.has_background() ? 32 : 0;
}

namespace {

std::shared_ptr<const SurfaceBound> bound_for(const NeusModel& model, const RenderOptions& opt) {
  if (opt.sampler != Sampler::fast || opt.warp) return nullptr;
  return cached_bound(model, opt.bound);
}

}  // namespace

RaySamples place_samples(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, std::uint64_t seed,
                         std::uint64_t chunk_index) {
  const auto bound = bound_for(model, opt);
  return sampling::place(model, rays, opt, resolved_outside(model, opt), bound.get(), seed, chunk_index);
}

RenderResult render_rays(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, std::uint64_t seed) {
  ray::check(rays);
  const Index N = rays.rows();
  const int n_out = resolved_outside(model, opt);
  const auto bound = bound_for(model, opt);
  ShadingOptions so;
  so.prune = opt.sampler == Sampler::fast;
  so.bound = bound.get();
  so.termination = opt.termination;
  so.refine_budget = opt.refine_budget;
  RenderResult out;
  out.rgb.resize(N, 3);
  out.depth.resize(N, 1);
  out.weight_sum.resize(N, 1);
  out.normal.resize(N, 3);
  out.dropped.resize(N, 1);
  const std::size_t chunk = std::size_t(std::max(opt.chunk_rays, 1));
  std::vector<RenderStats> stats(num_chunks(std::size_t(N), chunk));
  parallel_chunks(std::size_t(N), chunk, opt.progress, [&](std::size_t b0, std::size_t e0, std::size_t ci) {
    const Tensorf rc = rays.middleRows(Index(b0), Index(e0 - b0));
    for (sampling::PlacedPart& part : sampling::place_parts(model, rc, opt, n_out, so.prune ? so.bound : nullptr, seed, ci)) {
      const ShadedChunk c = shade(model, ray::rows_of(rc, part.rows), part.rs, opt, so);
      for (Index& r : part.rows) r += Index(b0);
      composite(c, opt.white_background, part.rows, out);
      add_stats(stats[ci], c, part.rs, part.network_rows, opt, out, part.rows);
    }
  });
  for (const RenderStats& s : stats) {  // in chunk order
    out.stats.rays += s.rays;
    out.stats.placement_sdf += s.placement_sdf;
    out.stats.shading_sdf += s.shading_sdf;
    out.stats.colour += s.colour;
    out.stats.background += s.background;
    out.stats.terminated += s.terminated;
    out.stats.fewer_samples += s.fewer_samples;
    out.stats.network_placed += s.network_placed;
    out.stats.max_dropped = std::max(out.stats.max_dropped, s.max_dropped);
    out.stats.sum_dropped += s.sum_dropped;
  }
  return out;
}

}  // namespace mneu
