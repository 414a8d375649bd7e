// field/train_render.cpp: the training render on the tape (render.hpp's render_rays_train).
//
// exact: every sample on the tape, NeuS's render_core as renderer.py computes it.
// fast: NeuS's own sample distances (placement without the surface bound: the field changes every
// step), then only the samples whose weight can matter go on the tape. Each inner interval's alpha is
// first estimated from the SDF at its two ends (the placement's values, plus the few it did not need,
// evaluated without the tape), as up_sample estimates it; along each ray, front to back:
//  - once the estimated transmittance is below opt.termination, the rest of the ray (its background
//    samples included) is dropped;
//  - of the samples before that, the lightest are dropped while the weight they and the terminated rest
//    could hold stays below opt.refine_budget (each sample's weight bounded as if the ray entered the
//    surface in its interval, for a 1-Lipschitz field).
// Dropped samples keep their estimated alpha as a constant (the transmittance of the samples behind them
// still sees them) and add no colour. The Eikonal term is the mean (within |x| < 1.2) over the kept
// samples and one in kEikonalStride of the dropped ones. With termination = refine_budget = 0 nothing is
// dropped, and without a background the result is exact's (tests/field/test_train_render.cpp).
#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/field/ray_samples.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/render_core.hpp>

namespace mneu {

using Eigen::Index;
using ad::Var;

namespace {

// Per-ray colour and weight sum from alpha (R x St) and colour (R x 3 St), as render_core composites.
void composite_taped(const Var<float>& alpha, const Var<float>& color, bool white, TrainRender& tr) {
  using namespace ad;
  const Index St = alpha.value().cols();
  const Var<float> weights = neus::weights(alpha);  // R x St
  // Per-ray colour sum over samples: weights repeated per channel (R x St*3), times colours, folded by a
  // constant (St*3 x 3) matrix.
  Tensorf rep = Tensorf::Zero(St, St * 3), fold = Tensorf::Zero(St * 3, 3);
  for (Index k = 0; k < St; ++k)
    for (int c = 0; c < 3; ++c) {
      rep(k, k * 3 + c) = 1.f;
      fold(k * 3 + c, c) = 1.f;
    }
  tr.weight_sum = sum_cols(weights);
  tr.rgb = matmul(mul(matmul(weights, constant(rep)), color), constant(fold));
  if (white) tr.rgb = add(tr.rgb, add_scalar(neg(tr.weight_sum), 1.f));
}

// NeuS's gradient_error: the mean of (|grad| - 1)^2 over the points with |x| < 1.2.
Var<float> eikonal_term(const Var<float>& gradient, const Tensorf& pts) {
  using namespace ad;
  Tensorf relax(pts.rows(), 1);
  for (Index i = 0; i < pts.rows(); ++i) relax(i, 0) = pts.row(i).norm() < 1.2f ? 1.f : 0.f;
  const Var<float> err = square(add_scalar(rownorm(gradient), -1.f));
  return div(sum(mul(err, constant(relax))), scalar(float(relax.sum()) + 1e-5f));
}

// A batch's samples as render_core sees them: R rays of S inner samples (points at the mid-points of
// their intervals, R*S x 3, ray-major) and n_out background samples, St = S + n_out per ray.
struct BatchSamples {
  Index R = 0, S = 0, n_out = 0, St = 0;
  float sample_dist = 0;
  Tensorf dist, mid;  // R x S
  Tensorf pts, dirs;  // R*S x 3
};

BatchSamples batch_samples(const Tensorf& rays, const RaySamples& rs, const RenderOptions& opt) {
  BatchSamples b;
  b.R = rays.rows();
  b.S = rs.z.cols();
  b.n_out = rs.z_out.cols();
  b.St = b.S + b.n_out;
  b.sample_dist = 2.f / float(opt.n_samples);
  ray::dists_and_mids(rs.z, b.sample_dist, b.dist, b.mid);
  b.pts = ray::points_at(rays, b.mid);
  b.dirs = ray::repeat_dirs(rays, b.S);
  return b;
}

// The background's samples over the whole feed (renderer.py's z_vals_feed): points and directions
// (R*St x 3) and interval lengths (R*St x 1).
void background_samples(const Tensorf& rays, const RaySamples& rs, const BatchSamples& b, Tensorf& pts, Tensorf& dirs,
                        Tensorf& dist) {
  Tensorf mid;
  ray::dists_and_mids(ray::background_feed(rs.z, rs.z_out), b.sample_dist, dist, mid);
  dist.resize(b.R * b.St, 1);
  pts = ray::points_at(rays, mid);
  dirs = ray::repeat_dirs(rays, b.St);
}

TrainRender render_exact(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, const RaySamples& rs) {
  using namespace ad;
  const BatchSamples b = batch_samples(rays, rs, opt);
  const Index R = b.R, S = b.S, n_out = b.n_out, St = b.St;
  const Tensorf& pts = b.pts;
  const Var<float> P = constant(pts), D = constant(b.dirs);
  const SdfOutput so = model.sdf_forward(P, true);
  const Var<float> col = model.color_forward(P, so.gradient, D, so.feature);  // (R*S) x 3
  const Var<float> inv_s = clamp(model.inv_s_forward(), 1e-6f, 1e6f);
  Tensorf half_dist = b.dist * 0.5f;
  half_dist.resize(R * S, 1);
  Var<float> alpha = reshape(neus::sample_alpha(so.sdf, rowdot(D, so.gradient), half_dist, inv_s, opt.cos_anneal_ratio), R, S);
  Var<float> color = reshape(col, R, S * 3);
  if (n_out > 0) {  // the background's alpha and colour where |x| >= 1, then its own samples beyond
    Tensorf inside(R, S), inside3(R, S * 3);
    for (Index r = 0; r < R; ++r)
      for (Index k = 0; k < S; ++k) {
        inside(r, k) = pts.row(r * S + k).norm() < 1.f ? 1.f : 0.f;
        for (int c = 0; c < 3; ++c) inside3(r, k * 3 + c) = inside(r, k);
      }
    Tensorf pts_b, dirs_b, dist_b;
    background_samples(rays, rs, b, pts_b, dirs_b, dist_b);
    const NerfOutput bo = model.background_forward(pts_b, dirs_b);
    const Var<float> ab = reshape(neus::background_alpha(bo.alpha, dist_b), R, St);
    const Var<float> cb = reshape(bo.rgb, R, St * 3);
    alpha = concat_cols(std::vector<Var<float>>{neus::select(inside, alpha, slice_cols(ab, 0, S)), slice_cols(ab, S, n_out)});
    color = concat_cols(std::vector<Var<float>>{neus::select(inside3, color, slice_cols(cb, 0, S * 3)),
                                                slice_cols(cb, S * 3, n_out * 3)});
  }
  TrainRender tr;
  composite_taped(alpha, color, opt.white_background, tr);
  tr.eikonal = eikonal_term(so.gradient, pts);
  tr.samples = R * St;
  tr.taped_sdf = R * S;
  tr.taped_background = n_out > 0 ? R * St : 0;
  return tr;
}

// The SDF at both ends of every inner interval, R x (S + 1): the placement's values, and without the tape
// those it did not evaluate (the last round's samples, and each ray's last interval's far end).
Tensorf interval_ends(const NeusModel& model, const Tensorf& rays, const RaySamples& rs, float sample_dist) {
  const Index R = rs.z.rows(), S = rs.z.cols();
  Tensorf ends(R, S + 1), z_all(R, S + 1);
  z_all.leftCols(S) = rs.z;
  z_all.col(S) = rs.z.col(S - 1).array() + sample_dist;
  std::vector<Index> missing;
  for (Index r = 0; r < R; ++r)
    for (Index k = 0; k <= S; ++k) {
      const float v = k < S && rs.sdf.size() ? rs.sdf(r, k) : std::numeric_limits<float>::quiet_NaN();
      ends(r, k) = v;
      if (!std::isfinite(v)) missing.push_back(r * (S + 1) + k);
    }
  if (missing.empty()) return ends;
  Tensorf P(Index(missing.size()), 3);
  for (std::size_t i = 0; i < missing.size(); ++i) {
    const Index r = missing[i] / (S + 1), k = missing[i] % (S + 1);
    for (int c = 0; c < 3; ++c) P(Index(i), c) = rays(r, c) + rays(r, 3 + c) * z_all(r, k);
  }
  const Tensorf v = sampling::sdf_at(model, P, nullptr);
  for (std::size_t i = 0; i < missing.size(); ++i) ends(missing[i] / (S + 1), missing[i] % (S + 1)) = v(Index(i), 0);
  return ends;
}

// One in kEikonalStride of the dropped inner samples (staggered along the rays) stays on the tape for the
// Eikonal term alone, so the field keeps its regularisation where no sample matters for the colour
// (empty space, behind the surface) and a field that blows up there is still seen.
constexpr Index kEikonalStride = 8;

// Which feed positions (r * St + k) go on the tape, and the constant alphas of the others.
struct TrainPlan {
  std::vector<Index> sdf_feed, sdf_inner;  // SDF-rendered samples: feed position, row of the inner points
  std::vector<Index> eikonal_inner;        // dropped inner samples that still feed the Eikonal term
  std::vector<Index> bg_feed;              // background-rendered samples: feed position
  Tensorf alpha;                           // R*St x 1: the estimated alpha where not on the tape, else 0
};

void plan_ray(Index r, const Tensorf& ends, const Tensorf& dist, const Tensorf& pts, bool background, float inv_s,
              const RenderOptions& opt, Index St, TrainPlan& plan) {
  const Index S = ends.cols() - 1;
  std::vector<char> inside(std::size_t(S), 1);
  std::vector<float> w(std::size_t(S), 0.f);
  float T = 1.f;
  Index term = S;
  for (Index k = 0; k < S; ++k) {
    if (background) inside[std::size_t(k)] = pts.row(r * S + k).norm() < 1.f;
    if (term == S && T < opt.termination) term = k;
    // Outside the unit sphere the background's alpha is unknown here: 0 keeps the estimate an upper bound.
    float a = 0.f;
    if (inside[std::size_t(k)]) {
      const float p = ends(r, k), n = ends(r, k + 1);
      a = std::clamp(neus::interval_alpha(p, n, inv_s), 0.f, 1.f);
      plan.alpha(r * St + k, 0) = a;
      // The weight the tape could give the sample: the SDF at its mid-point is at least max(p, n) - dist / 2
      // for a 1-Lipschitz field, and the cosine at most 1, so its alpha is at most that of an interval
      // entering the surface from max(p, n) (an interval holding the SDF's minimum is not missed).
      const float hi = std::max(p, n), len = float(dist(r, k));
      w[std::size_t(k)] = std::clamp(neus::interval_alpha(hi, hi - len, inv_s), 0.f, 1.f) * T;
    }
    T = neus::transmit(T, a);
  }
  const bool spent = term < S || T < opt.termination;  // the background behind is dropped too
  double dropped = 0;
  for (Index k = term; k < S; ++k) dropped += w[std::size_t(k)];
  if (spent) dropped += T;
  std::vector<Index> order;
  for (Index k = 0; k < term; ++k)
    if (inside[std::size_t(k)]) order.push_back(k);
  std::stable_sort(order.begin(), order.end(), [&](Index a, Index b) { return w[std::size_t(a)] < w[std::size_t(b)]; });
  std::vector<char> keep(std::size_t(S), 0);
  std::size_t first_kept = 0;
  while (first_kept < order.size() && dropped + w[std::size_t(order[first_kept])] < opt.refine_budget)
    dropped += w[std::size_t(order[first_kept++])];
  for (std::size_t i = first_kept; i < order.size(); ++i) keep[std::size_t(order[i])] = 1;
  for (Index k = 0; k < S; ++k) {
    if (keep[std::size_t(k)]) {
      plan.sdf_feed.push_back(r * St + k);
      plan.sdf_inner.push_back(r * S + k);
      plan.alpha(r * St + k, 0) = 0.f;
    } else if (!inside[std::size_t(k)] && k < term) {
      plan.bg_feed.push_back(r * St + k);
    } else if (inside[std::size_t(k)] && (k + r) % kEikonalStride == 0) {
      plan.eikonal_inner.push_back(r * S + k);
    }
  }
  if (!spent)
    for (Index k = S; k < St; ++k) plan.bg_feed.push_back(r * St + k);
}

Tensorf rows_of(const Tensorf& a, const std::vector<Index>& idx) {
  Tensorf out(Index(idx.size()), a.cols());
  for (std::size_t i = 0; i < idx.size(); ++i) out.row(Index(i)) = a.row(idx[i]);
  return out;
}

TrainRender render_fast(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, const RaySamples& rs) {
  using namespace ad;
  const BatchSamples b = batch_samples(rays, rs, opt);
  const Index R = b.R, S = b.S, St = b.St;
  const Tensorf ends = interval_ends(model, rays, rs, b.sample_dist);
  TrainPlan plan;
  plan.alpha = Tensorf::Zero(R * St, 1);
  const float inv_s_now = std::clamp(model.inv_s(), 1e-6f, 1e6f);
  for (Index r = 0; r < R; ++r) plan_ray(r, ends, b.dist, b.pts, b.n_out > 0, inv_s_now, opt, St, plan);

  Var<float> alpha = constant(plan.alpha);
  Var<float> color = constant(Tensorf(Tensorf::Zero(R * St, 3)));
  TrainRender tr;
  tr.eikonal = scalar(0.f);
  const Index K = Index(plan.sdf_inner.size());
  std::vector<Index> on_tape = plan.sdf_inner;  // the kept samples first, then the Eikonal-only ones
  on_tape.insert(on_tape.end(), plan.eikonal_inner.begin(), plan.eikonal_inner.end());
  if (!on_tape.empty()) {
    const Tensorf p = rows_of(b.pts, on_tape);
    const SdfOutput so = model.sdf_forward(constant(p), true);
    tr.eikonal = eikonal_term(so.gradient, p);
    if (K > 0) {
      // The kept samples' rows of the SDF outputs (all of them when no sample is there for the Eikonal term alone).
      std::vector<Index> first(static_cast<std::size_t>(K));
      std::iota(first.begin(), first.end(), Index(0));
      const bool all = K == Index(on_tape.size());
      auto kept = [&](const Var<float>& v) { return all ? v : gather_rows(v, first); };
      const Var<float> P = constant(all ? p : rows_of(p, first)), D = constant(rows_of(b.dirs, plan.sdf_inner));
      const Var<float> g = kept(so.gradient);
      const Var<float> col = model.color_forward(P, g, D, kept(so.feature));
      const Var<float> inv_s = clamp(model.inv_s_forward(), 1e-6f, 1e6f);
      Tensorf half_dist(K, 1);
      for (Index i = 0; i < K; ++i) half_dist(i, 0) = b.dist(plan.sdf_inner[std::size_t(i)] / S, plan.sdf_inner[std::size_t(i)] % S) * 0.5f;
      const Var<float> f = kept(so.sdf);
      const Var<float> a = neus::sample_alpha(f, rowdot(D, g), half_dist, inv_s, opt.cos_anneal_ratio);
      alpha = add(alpha, scatter_add_rows(a, plan.sdf_feed, R * St));
      color = add(color, scatter_add_rows(col, plan.sdf_feed, R * St));
    }
  }
  if (!plan.bg_feed.empty()) {
    Tensorf pts_b, dirs_b, dist_b;
    background_samples(rays, rs, b, pts_b, dirs_b, dist_b);
    const NerfOutput bo = model.background_forward(rows_of(pts_b, plan.bg_feed), rows_of(dirs_b, plan.bg_feed));
    alpha = add(alpha, scatter_add_rows(neus::background_alpha(bo.alpha, rows_of(dist_b, plan.bg_feed)), plan.bg_feed, R * St));
    color = add(color, scatter_add_rows(bo.rgb, plan.bg_feed, R * St));
  }
  composite_taped(reshape(alpha, R, St), reshape(color, R, St * 3), opt.white_background, tr);
  tr.samples = R * St;
  tr.taped_sdf = K;
  tr.taped_eikonal = Index(plan.eikonal_inner.size());
  tr.taped_background = Index(plan.bg_feed.size());
  return tr;
}

}  // namespace

TrainRender render_rays_train(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, std::uint64_t seed) {
  ray::check(rays);
  if (opt.warp) throw Error("render: the training render does not take a warp (bending is inference only)");
  RaySamples rs;
  {
    ad::NoGrad off;
    // Placement without the surface bound: the field changes every step, and a bound of an older field
    // would not hold.
    rs = sampling::place(model, rays, opt, resolved_outside(model, opt), nullptr, seed, 0);
  }
  return opt.sampler == Sampler::exact ? render_exact(model, rays, opt, rs) : render_fast(model, rays, opt, rs);
}

}  // namespace mneu
