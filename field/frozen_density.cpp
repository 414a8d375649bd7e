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
#include <mneu/field/ray_samples.hpp>

namespace mneu {

using Eigen::Index;

namespace {

float sigmoidf(float x) { return 1.f / (1.f + std::exp(-x)); }

struct ChunkOut {
  std::vector<Index> sample;  // row in the chunk's sample arrays
  std::vector<Index> count;   // kept per ray
  std::vector<float> w;
  Tensorf pts, nrm, dirs, feat;  // the chunk's samples (all), rows picked by `sample`
  Tensorf constant_rgb, dropped, depth, weight_sum;
  std::int64_t total = 0;
};

}  // namespace

FrozenRays freeze_rays(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt_in, float min_weight) {
  if (rays.cols() != 6) throw Error("freeze_rays: rays must be N x 6 (origin, direction)");
  for (Index r = 0; r < rays.rows(); ++r)
    if (!rays.row(r).allFinite() || !(rays.row(r).tail<3>().squaredNorm() > 0.f))
      throw Error("freeze_rays: ray " + std::to_string(r) + " is not finite or has a zero direction");
  if (!(min_weight >= 0)) throw Error("freeze_rays: min_weight must be >= 0");
  if (opt_in.warp) throw Error("freeze_rays: a warped (bent) render cannot be cached; the colour edit works on the unwarped field");
  RenderOptions opt = opt_in;
  opt.perturb = false;
  const Index N = rays.rows();
  const float sample_dist = 2.f / float(opt.n_samples);
  const float inv_s = std::clamp(model.inv_s(), 1e-6f, 1e6f), a = opt.cos_anneal_ratio;
  const std::size_t chunk = std::size_t(std::max(opt.chunk_rays, 1));
  std::vector<ChunkOut> outs(num_chunks(std::size_t(N), chunk));
  parallel_chunks(std::size_t(N), chunk, [&](std::size_t b0, std::size_t e0, std::size_t ci) {
    ChunkOut& co = outs[ci];
    const Tensorf rc = rays.middleRows(Index(b0), Index(e0 - b0));
    const Index R = rc.rows();
    const RaySamples rs = place_samples(model, rc, opt, 0, ci);
    const Index S = rs.z.cols(), n_out = rs.z_out.cols(), St = S + n_out;
    Tensorf dist, mid;
    ray::dists_and_mids(rs.z, sample_dist, dist, mid);
    co.pts = ray::points_at(rc, mid);
    co.dirs = ray::repeat_dirs(rc, S);
    SdfValues sv = model.sdf_infer(co.pts, true, true);
    Tensorf alpha(R, St), zmid(R, St), bg = Tensorf::Zero(R * St, 3);
    std::vector<float> inside(std::size_t(R * S));
    for (Index r = 0; r < R; ++r)
      for (Index k = 0; k < S; ++k) {
        const Index i = r * S + k;
        const float tc = co.dirs.row(i).dot(sv.gradient.row(i));
        const float ic = -(std::max(-tc * 0.5f + 0.5f, 0.f) * (1.f - a) + std::max(-tc, 0.f) * a);
        const float nxt = sv.sdf(i, 0) + ic * dist(r, k) * 0.5f, prv = sv.sdf(i, 0) - ic * dist(r, k) * 0.5f;
        const float pc = sigmoidf(prv * inv_s), nc = sigmoidf(nxt * inv_s);
        alpha(r, k) = std::clamp((pc - nc + 1e-5f) / (pc + 1e-5f), 0.f, 1.f);
        zmid(r, k) = mid(r, k);
        inside[std::size_t(i)] = co.pts.row(i).norm() < 1.f ? 1.f : 0.f;
      }
    if (n_out > 0) {
      const Tensorf zf = ray::background_feed(rs.z, rs.z_out);
      Tensorf dist_b, mid_b;
      ray::dists_and_mids(zf, sample_dist, dist_b, mid_b);
      const BackgroundValues bv = model.background_infer(ray::points_at(rc, mid_b), ray::repeat_dirs(rc, St));
      for (Index r = 0; r < R; ++r)
        for (Index k = 0; k < St; ++k) {
          const float raw = bv.alpha(r * St + k, 0);
          const float dens = raw > 20.f ? raw : std::log1p(std::exp(raw));
          const float ab = 1.f - std::exp(-dens * dist_b(r, k));
          if (k < S) {
            const float in = inside[std::size_t(r * S + k)];
            alpha(r, k) = alpha(r, k) * in + ab * (1.f - in);
            bg.row(r * St + k) = bv.rgb.row(r * St + k) * (1.f - in);
          } else {
            alpha(r, k) = ab;
            bg.row(r * St + k) = bv.rgb.row(r * St + k);
            zmid(r, k) = mid_b(r, k);
          }
        }
    }
    co.constant_rgb = Tensorf::Zero(R, 3);
    co.dropped = Tensorf::Zero(R, 1);
    co.depth.resize(R, 1);
    co.weight_sum.resize(R, 1);
    co.count.assign(std::size_t(R), 0);
    for (Index r = 0; r < R; ++r) {
      float T = 1.f, ws = 0.f, depth = 0.f, drop = 0.f;
      Eigen::Vector3f c = Eigen::Vector3f::Zero();
      for (Index k = 0; k < St; ++k) {
        const float w = alpha(r, k) * T;
        T *= 1.f - alpha(r, k) + 1e-7f;
        ws += w;
        depth += w * zmid(r, k);
        // Without a background NeRF the renderer colours every inner sample by the colour network, inside
        // the unit sphere or not; with one, samples outside it take the background's colour.
        const bool net = k < S && (n_out == 0 || inside[std::size_t(r * S + k)] > 0.f);
        if (!net) {
          for (int ch = 0; ch < 3; ++ch) c[ch] += w * bg(r * St + k, ch);
          continue;
        }
        ++co.total;
        if (w >= min_weight && w > 0.f) {
          co.sample.push_back(r * S + k);
          co.w.push_back(w);
          ++co.count[std::size_t(r)];
        } else {
          drop += w;
        }
      }
      if (opt.white_background) c.array() += 1.f - ws;
      for (int ch = 0; ch < 3; ++ch) co.constant_rgb(r, ch) = c[ch];
      co.dropped(r, 0) = drop;
      co.depth(r, 0) = depth;
      co.weight_sum(r, 0) = ws;
    }
    // Keep only the kept samples' rows.
    const Index K = Index(co.sample.size());
    Tensorf p(K, 3), n(K, 3), d(K, 3), f(K, sv.feature.cols());
    for (Index j = 0; j < K; ++j) {
      const Index i = co.sample[std::size_t(j)];
      p.row(j) = co.pts.row(i);
      n.row(j) = sv.gradient.row(i);
      d.row(j) = co.dirs.row(i);
      f.row(j) = sv.feature.row(i);
    }
    co.pts = std::move(p);
    co.nrm = std::move(n);
    co.dirs = std::move(d);
    co.feat = std::move(f);
  });
  FrozenRays fr;
  fr.n_rays = N;
  Index K = 0, F = 0;
  for (const ChunkOut& co : outs) {
    K += Index(co.w.size());
    F = std::max<Index>(F, co.feat.cols());
  }
  fr.points.resize(K, 3);
  fr.normals.resize(K, 3);
  fr.dirs.resize(K, 3);
  fr.features.resize(K, F);
  fr.weights.resize(K, 1);
  fr.constant_rgb.resize(N, 3);
  fr.dropped.resize(N, 1);
  fr.depth.resize(N, 1);
  fr.weight_sum.resize(N, 1);
  fr.offset.assign(std::size_t(N) + 1, 0);
  Index k = 0, r0 = 0;
  for (ChunkOut& co : outs) {
    const Index n = Index(co.w.size()), R = co.constant_rgb.rows();
    if (n > 0) {
      fr.points.middleRows(k, n) = co.pts;
      fr.normals.middleRows(k, n) = co.nrm;
      fr.dirs.middleRows(k, n) = co.dirs;
      fr.features.middleRows(k, n) = co.feat;
      for (Index j = 0; j < n; ++j) fr.weights(k + j, 0) = co.w[std::size_t(j)];
    }
    fr.constant_rgb.middleRows(r0, R) = co.constant_rgb;
    fr.dropped.middleRows(r0, R) = co.dropped;
    fr.depth.middleRows(r0, R) = co.depth;
    fr.weight_sum.middleRows(r0, R) = co.weight_sum;
    for (Index r = 0; r < R; ++r) fr.offset[std::size_t(r0 + r + 1)] = fr.offset[std::size_t(r0 + r)] + co.count[std::size_t(r)];
    fr.total_samples += co.total;
    k += n;
    r0 += R;
    co = ChunkOut{};  // release the chunk as it is merged: peak memory stays near one copy of the cache
  }
  return fr;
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
