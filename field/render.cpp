// field/render.cpp: NeuS's renderer (renderer.py), inference (plain tensors, parallel over ray chunks)
// and training (tape). Equations and constants follow the reference; see render.hpp.
#include <mneu/field/render.hpp>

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

// Counter-based uniform numbers in [0, 1): splitmix64 of (seed, chunk, k). Independent of threads.
struct Rng {
  std::uint64_t s;
  Rng(std::uint64_t seed, std::uint64_t chunk) : s(seed * 0x9E3779B97F4A7C15ull ^ (chunk + 1) * 0xD1B54A32D192ED03ull) {}
  double next() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return double(z >> 11) * 0x1.0p-53;
  }
};

float sigmoidf(float x) { return 1.f / (1.f + std::exp(-x)); }

// torch.linspace(a, b, n) in float.
std::vector<float> linspace(float a, float b, int n) {
  std::vector<float> v(n);
  if (n == 1) {
    v[0] = a;
    return v;
  }
  const float step = (b - a) / float(n - 1);
  for (int i = 0; i < n; ++i) v[i] = i < n / 2 ? a + step * float(i) : b - step * float(n - 1 - i);
  return v;
}

// up_sample: new distances from the weights of the current ones, with inv_s fixed (renderer.py).
Tensorf up_sample(const Tensorf& rays, const Tensorf& z, const Tensorf& sdf, int n_new, float inv_s) {
  const Index R = z.rows(), S = z.cols();
  Tensorf out(R, n_new);
  const std::vector<float> u = linspace(0.5f / float(n_new), 1.f - 0.5f / float(n_new), n_new);
  std::vector<float> cosv(S - 1), w(S - 1), cdf(S);
  for (Index r = 0; r < R; ++r) {
    auto radius = [&](Index k) {
      float s = 0;
      for (int c = 0; c < 3; ++c) {
        const float x = rays(r, c) + rays(r, 3 + c) * z(r, k);
        s += x * x;
      }
      return std::sqrt(s);
    };
    for (Index k = 0; k + 1 < S; ++k) cosv[k] = (sdf(r, k + 1) - sdf(r, k)) / (z(r, k + 1) - z(r, k) + 1e-5f);
    float T = 1.f;
    for (Index k = 0; k + 1 < S; ++k) {
      const bool inside = radius(k) < 1.f || radius(k + 1) < 1.f;
      float c = std::min(k == 0 ? 0.f : cosv[k - 1], cosv[k]);
      c = std::clamp(c, -1e3f, 0.f) * (inside ? 1.f : 0.f);
      const float dist = z(r, k + 1) - z(r, k), mid = (sdf(r, k) + sdf(r, k + 1)) * 0.5f;
      const float prev_cdf = sigmoidf((mid - c * dist * 0.5f) * inv_s);
      const float next_cdf = sigmoidf((mid + c * dist * 0.5f) * inv_s);
      const float alpha = (prev_cdf - next_cdf + 1e-5f) / (prev_cdf + 1e-5f);
      w[k] = alpha * T;
      T *= 1.f - alpha + 1e-7f;
    }
    // sample_pdf (NeRF), det = True.
    float total = 0;
    for (Index k = 0; k + 1 < S; ++k) total += w[k] + 1e-5f;
    cdf[0] = 0;
    float acc = 0;
    for (Index k = 0; k + 1 < S; ++k) {
      acc += (w[k] + 1e-5f) / total;
      cdf[k + 1] = acc;
    }
    for (int j = 0; j < n_new; ++j) {
      const Index ind = Index(std::upper_bound(cdf.begin(), cdf.end(), u[j]) - cdf.begin());  // searchsorted right
      const Index below = std::max<Index>(0, ind - 1), above = std::min<Index>(S - 1, ind);
      float denom = cdf[above] - cdf[below];
      if (denom < 1e-5f) denom = 1.f;
      const float t = (u[j] - cdf[below]) / denom;
      out(r, j) = z(r, below) + t * (z(r, above) - z(r, below));
    }
  }
  return out;
}

// cat_z_vals: merge and sort; carry sdf values along (new ones evaluated unless last).
void merge_sorted(Tensorf& z, Tensorf& sdf, const Tensorf& z_new, const Tensorf* sdf_new) {
  const Index R = z.rows(), S = z.cols(), n = z_new.cols();
  Tensorf zz(R, S + n), ss(sdf_new ? R : 0, S + n);
  std::vector<Index> idx(S + n);
  std::vector<float> all(S + n), alls(S + n);
  for (Index r = 0; r < R; ++r) {
    for (Index k = 0; k < S; ++k) all[k] = z(r, k);
    for (Index k = 0; k < n; ++k) all[S + k] = z_new(r, k);
    std::iota(idx.begin(), idx.end(), 0);
    std::stable_sort(idx.begin(), idx.end(), [&](Index a, Index b) { return all[a] < all[b]; });
    for (Index k = 0; k < S + n; ++k) zz(r, k) = all[idx[k]];
    if (sdf_new) {
      for (Index k = 0; k < S; ++k) alls[k] = sdf(r, k);
      for (Index k = 0; k < n; ++k) alls[S + k] = (*sdf_new)(r, k);
      for (Index k = 0; k < S + n; ++k) ss(r, k) = alls[idx[k]];
    }
  }
  z = std::move(zz);
  if (sdf_new) sdf = std::move(ss);
}

void check_rays(const Tensorf& rays) {
  if (rays.cols() != 6) throw Error("render: rays must be N x 6 (origin, direction), got " + std::to_string(rays.cols()) + " columns");
  for (Index r = 0; r < rays.rows(); ++r) {
    if (!rays.row(r).allFinite()) throw Error("render: ray " + std::to_string(r) + " contains NaN or Inf");
    // near/far divide by d.d: a zero direction would make every output NaN.
    if (!(rays.row(r).tail<3>().squaredNorm() > 0.f)) throw Error("render: ray " + std::to_string(r) + " has a zero direction");
  }
}



// The SDF alone at sample points (up-sampling), through the warp when there is one: empty points take
// the warp's sdf and are not sent to the network.
Tensorf sdf_at(const NeusModel& model, const Tensorf& pts, const PointWarp* warp) {
  if (!warp) return model.sdf_infer(pts, false, false).sdf;
  WarpedPoints wp;
  warp->apply(pts, false, wp);
  const Index N = pts.rows();
  std::vector<Index> keep;
  keep.reserve(std::size_t(N));
  for (Index i = 0; i < N; ++i)
    if (!wp.empty[std::size_t(i)]) keep.push_back(i);
  Tensorf src(Index(keep.size()), 3);
  for (std::size_t j = 0; j < keep.size(); ++j) src.row(Index(j)) = wp.points.row(keep[j]);
  const Tensorf s = keep.empty() ? Tensorf(0, 1) : model.sdf_infer(src, false, false).sdf;
  Tensorf out = wp.empty_sdf;
  for (std::size_t j = 0; j < keep.size(); ++j) out(keep[j], 0) = s(Index(j), 0);
  return out;
}

// Everything render_core needs at the sample points through the warp: sdf, gradient in posed space
// (J^T grad_src), colour (0 where empty).
void warped_values(const NeusModel& model, const Tensorf& pts, const Tensorf& dirs, const PointWarp& warp,
                   SdfValues& sv, Tensorf& col) {
  WarpedPoints wp;
  warp.apply(pts, true, wp);
  const Index N = pts.rows();
  std::vector<Index> keep;
  keep.reserve(std::size_t(N));
  for (Index i = 0; i < N; ++i)
    if (!wp.empty[std::size_t(i)]) keep.push_back(i);
  const Index M = Index(keep.size());
  Tensorf src(M, 3), dsrc(M, 3);
  for (Index j = 0; j < M; ++j) {
    const Index i = keep[std::size_t(j)];
    src.row(j) = wp.points.row(i);
    const Eigen::Vector3f d = dirs.row(i).transpose();
    Eigen::Vector3f jd;
    for (int a = 0; a < 3; ++a) jd[a] = wp.jacobian(i, 3 * a) * d[0] + wp.jacobian(i, 3 * a + 1) * d[1] + wp.jacobian(i, 3 * a + 2) * d[2];
    const float n = jd.norm();
    if (n > 0) jd *= d.norm() / n;
    else jd = d;
    for (int a = 0; a < 3; ++a) dsrc(j, a) = jd[a];
  }
  sv.sdf = wp.empty_sdf;
  sv.gradient = wp.empty_gradient;
  col = Tensorf::Zero(N, 3);
  if (M == 0) return;
  const SdfValues s = model.sdf_infer(src, true, true);
  const Tensorf c = model.color_infer(src, s.gradient, dsrc, s.feature);
  for (Index j = 0; j < M; ++j) {
    const Index i = keep[std::size_t(j)];
    sv.sdf(i, 0) = s.sdf(j, 0);
    for (int b = 0; b < 3; ++b)
      sv.gradient(i, b) = wp.jacobian(i, b) * s.gradient(j, 0) + wp.jacobian(i, 3 + b) * s.gradient(j, 1) +
                          wp.jacobian(i, 6 + b) * s.gradient(j, 2);
    col.row(i) = c.row(j);
  }
}

}  // namespace

namespace ray {

Tensorf points_at(const Tensorf& rays, const Tensorf& z) {
  const Index R = z.rows(), S = z.cols();
  Tensorf p(R * S, 3);
  for (Index r = 0; r < R; ++r)
    for (Index k = 0; k < S; ++k)
      for (int c = 0; c < 3; ++c) p(r * S + k, c) = rays(r, c) + rays(r, 3 + c) * z(r, k);
  return p;
}

// z_vals_feed of renderer.py: inner and background distances merged and sorted. For rays whose sphere
// lies behind the origin (far < 0) the background distances come first; unsorted, their intervals
// would be negative and alpha = 1 - exp(+...) would blow up.
Tensorf background_feed(const Tensorf& z, const Tensorf& z_out) {
  Tensorf zf = z, unused;
  merge_sorted(zf, unused, z_out, nullptr);
  return zf;
}

// Distances between samples (the last gets sample_dist) and mid-interval distances.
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

Tensorf repeat_dirs(const Tensorf& rays, Index S) {
  Tensorf d(rays.rows() * S, 3);
  for (Index r = 0; r < rays.rows(); ++r)
    for (Index k = 0; k < S; ++k) d.row(r * S + k) = rays.row(r).rightCols(3);
  return d;
}

}  // namespace ray

using ray::background_feed;
using ray::dists_and_mids;
using ray::points_at;
using ray::repeat_dirs;

int resolved_outside(const NeusModel& model, const RenderOptions& opt) {
  if (opt.n_outside >= 0) {
    if (opt.n_outside > 0 && !model.has_background())
      throw Error("render: n_outside > 0 needs a model with a background NeRF");
    return opt.n_outside;
  }
  return model.has_background() ? 32 : 0;
}

RaySamples place_samples(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, std::uint64_t seed,
                         std::uint64_t chunk_index) {
  const Index R = rays.rows();
  const int S = opt.n_samples, n_out = resolved_outside(model, opt);
  Rng rng(seed, chunk_index);
  const std::vector<float> lin = linspace(0.f, 1.f, S);
  RaySamples rs;
  rs.z.resize(R, S);
  Tensorf far(R, 1);
  for (Index r = 0; r < R; ++r) {
    const Eigen::Vector3f o = rays.row(r).head<3>().transpose(), d = rays.row(r).tail<3>().transpose();
    const float a = d.squaredNorm(), b = 2.f * o.dot(d);
    const float mid = 0.5f * (-b) / a, near = mid - 1.f;
    far(r, 0) = mid + 1.f;
    const float t = opt.perturb ? float(rng.next()) - 0.5f : 0.f;
    for (int k = 0; k < S; ++k) rs.z(r, k) = near + (far(r, 0) - near) * lin[k] + t * 2.f / float(S);
  }
  if (n_out > 0) {
    // The end point is computed in double, as Python does before torch.linspace sees it.
    const std::vector<float> base = linspace(1e-3f, float(1.0 - 1.0 / (double(n_out) + 1.0)), n_out);
    rs.z_out.resize(R, n_out);
    std::vector<float> zo(n_out);
    for (Index r = 0; r < R; ++r) {
      for (int k = 0; k < n_out; ++k) {
        if (opt.perturb) {
          const float lo = k == 0 ? base[0] : 0.5f * (base[k] + base[k - 1]);
          const float hi = k + 1 == n_out ? base[k] : 0.5f * (base[k] + base[k + 1]);
          zo[k] = lo + (hi - lo) * float(rng.next());
        } else {
          zo[k] = base[k];
        }
      }
      for (int k = 0; k < n_out; ++k) rs.z_out(r, k) = far(r, 0) / zo[n_out - 1 - k] + 1.f / float(S);
    }
  }
  if (opt.n_importance > 0 && opt.up_sample_steps > 0) {
    Tensorf sdf = sdf_at(model, points_at(rays, rs.z), opt.warp);
    sdf.resize(R, S);  // row-major (R*S x 1) -> (R x S)
    const int per = opt.n_importance / opt.up_sample_steps;
    for (int i = 0; i < opt.up_sample_steps; ++i) {
      const Tensorf z_new = up_sample(rays, rs.z, sdf, per, 64.f * float(1 << i));
      const bool last = i + 1 == opt.up_sample_steps;
      if (!last) {
        Tensorf s_new = sdf_at(model, points_at(rays, z_new), opt.warp);
        s_new.resize(R, per);
        merge_sorted(rs.z, sdf, z_new, &s_new);
      } else {
        merge_sorted(rs.z, sdf, z_new, nullptr);
      }
    }
  }
  return rs;
}

RenderResult render_rays(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, std::uint64_t seed) {
  check_rays(rays);
  const Index N = rays.rows();
  RenderResult out;
  out.rgb.resize(N, 3);
  out.depth.resize(N, 1);
  out.weight_sum.resize(N, 1);
  out.normal.resize(N, 3);
  const float sample_dist = 2.f / float(opt.n_samples);
  const float inv_s = std::clamp(model.inv_s(), 1e-6f, 1e6f), a = opt.cos_anneal_ratio;
  parallel_chunks(std::size_t(N), std::size_t(opt.chunk_rays), [&](std::size_t b0, std::size_t e0, std::size_t ci) {
    const Tensorf rc = rays.middleRows(Index(b0), Index(e0 - b0));
    const Index R = rc.rows();
    const RaySamples rs = place_samples(model, rc, opt, seed, ci);
    const Index S = rs.z.cols(), n_out = rs.z_out.cols();
    Tensorf dist, mid;
    dists_and_mids(rs.z, sample_dist, dist, mid);
    const Tensorf pts = points_at(rc, mid), dirs = repeat_dirs(rc, S);
    SdfValues sv;
    Tensorf col;
    if (!opt.warp) {
      sv = model.sdf_infer(pts, true, true);
      col = model.color_infer(pts, sv.gradient, dirs, sv.feature);
    } else {
      warped_values(model, pts, dirs, *opt.warp, sv, col);
    }
    const Index St = S + n_out;
    Tensorf alpha(R, St), color(R * St, 3), zmid(R, St);
    std::vector<float> inside(std::size_t(R * S));
    for (Index r = 0; r < R; ++r)
      for (Index k = 0; k < S; ++k) {
        const Index i = r * S + k;
        const float tc = dirs.row(i).dot(sv.gradient.row(i));
        const float ic = -(std::max(-tc * 0.5f + 0.5f, 0.f) * (1.f - a) + std::max(-tc, 0.f) * a);
        const float nxt = sv.sdf(i, 0) + ic * dist(r, k) * 0.5f, prv = sv.sdf(i, 0) - ic * dist(r, k) * 0.5f;
        const float pc = sigmoidf(prv * inv_s), nc = sigmoidf(nxt * inv_s);
        alpha(r, k) = std::clamp((pc - nc + 1e-5f) / (pc + 1e-5f), 0.f, 1.f);
        color.row(r * St + k) = col.row(i);
        zmid(r, k) = mid(r, k);
        inside[i] = pts.row(i).norm() < 1.f ? 1.f : 0.f;
      }
    if (n_out > 0) {
      // render_core_outside on the sorted union of distances; mixed in where |x| >= 1.
      const Tensorf zf = background_feed(rs.z, rs.z_out);
      Tensorf dist_b, mid_b;
      dists_and_mids(zf, sample_dist, dist_b, mid_b);
      const Tensorf pts_b = points_at(rc, mid_b), dirs_b = repeat_dirs(rc, St);
      const BackgroundValues bv = model.background_infer(pts_b, dirs_b);
      for (Index r = 0; r < R; ++r)
        for (Index k = 0; k < St; ++k) {
          const float raw = bv.alpha(r * St + k, 0);
          const float dens = raw > 20.f ? raw : std::log1p(std::exp(raw));  // F.softplus
          const float ab = 1.f - std::exp(-dens * dist_b(r, k));
          if (k < S) {
            const float in = inside[std::size_t(r * S + k)];
            alpha(r, k) = alpha(r, k) * in + ab * (1.f - in);
            color.row(r * St + k) = color.row(r * St + k) * in + bv.rgb.row(r * St + k) * (1.f - in);
          } else {
            alpha(r, k) = ab;
            color.row(r * St + k) = bv.rgb.row(r * St + k);
            zmid(r, k) = mid_b(r, k);
          }
        }
    }
    for (Index r = 0; r < R; ++r) {
      float T = 1.f, ws = 0.f, depth = 0.f;
      Eigen::Vector3f c = Eigen::Vector3f::Zero(), nrm = Eigen::Vector3f::Zero();
      for (Index k = 0; k < St; ++k) {
        const float w = alpha(r, k) * T;
        T *= 1.f - alpha(r, k) + 1e-7f;
        ws += w;
        c += w * color.row(r * St + k).transpose();
        depth += w * zmid(r, k);
        if (k < S) nrm += w * inside[std::size_t(r * S + k)] * sv.gradient.row(r * S + k).transpose();
      }
      if (opt.white_background) c.array() += 1.f - ws;
      const Index o = Index(b0) + r;
      for (int ch = 0; ch < 3; ++ch) {  // (element-wise: GCC 12 warns on a 16-float packet path for row = Vector3f)
        out.rgb(o, ch) = c[ch];
        out.normal(o, ch) = nrm[ch];
      }
      out.depth(o, 0) = depth;
      out.weight_sum(o, 0) = ws;
    }
  });
  return out;
}

TrainRender render_rays_train(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, std::uint64_t seed) {
  using namespace ad;
  check_rays(rays);
  if (opt.warp) throw Error("render: the training render does not take a warp (bending is inference only)");
  RaySamples rs;
  {
    NoGrad off;
    rs = place_samples(model, rays, opt, seed, 0);
  }
  const Index R = rays.rows(), S = rs.z.cols(), n_out = rs.z_out.cols(), St = S + n_out;
  const float sample_dist = 2.f / float(opt.n_samples), a = opt.cos_anneal_ratio;
  Tensorf dist, mid;
  dists_and_mids(rs.z, sample_dist, dist, mid);
  const Tensorf pts = points_at(rays, mid), dirs = repeat_dirs(rays, S);
  const Var<float> P = constant(pts), D = constant(dirs);
  const SdfOutput so = model.sdf_forward(P, true);
  const Var<float> col = model.color_forward(P, so.gradient, D, so.feature);  // (R*S) x 3
  const Var<float> inv_s = clamp(model.inv_s_forward(), 1e-6f, 1e6f);
  const Var<float> tc = rowdot(D, so.gradient);
  const Var<float> ic = neg(add(scale(relu(add_scalar(scale(tc, -0.5f), 0.5f)), 1.f - a), scale(relu(neg(tc)), a)));
  Tensorf half_dist = dist * 0.5f;
  half_dist.resize(R * S, 1);
  const Var<float> hd = mul(ic, constant(half_dist));
  const Var<float> pc = sigmoid(mul(sub(so.sdf, hd), inv_s)), nc = sigmoid(mul(add(so.sdf, hd), inv_s));
  Var<float> alpha = reshape(clamp(div(add_scalar(sub(pc, nc), 1e-5f), add_scalar(pc, 1e-5f)), 0.f, 1.f), R, S);
  Var<float> color = reshape(col, R, S * 3);
  Tensorf inside(R, S), inside3(R, S * 3), relax(R * S, 1);
  for (Index r = 0; r < R; ++r)
    for (Index k = 0; k < S; ++k) {
      const float nrm = pts.row(r * S + k).norm();
      inside(r, k) = nrm < 1.f ? 1.f : 0.f;
      for (int c = 0; c < 3; ++c) inside3(r, k * 3 + c) = inside(r, k);
      relax(r * S + k, 0) = nrm < 1.2f ? 1.f : 0.f;
    }
  if (n_out > 0) {
    const Tensorf zf = background_feed(rs.z, rs.z_out);
    Tensorf dist_b, mid_b;
    dists_and_mids(zf, sample_dist, dist_b, mid_b);
    Tensorf db = dist_b;
    db.resize(R * St, 1);
    const NerfOutput bo = model.background_forward(points_at(rays, mid_b), repeat_dirs(rays, St));
    const Var<float> ab =
        reshape(add_scalar(neg(exp(neg(mul(softplus(bo.alpha, 1.f, 20.f), constant(db))))), 1.f), R, St);
    const Var<float> cb = reshape(bo.rgb, R, St * 3);
    const Var<float> in = constant(inside), out = constant(Tensorf((1.f - inside.array()).matrix()));
    const Var<float> in3 = constant(inside3), out3 = constant(Tensorf((1.f - inside3.array()).matrix()));
    alpha = concat_cols(std::vector<Var<float>>{add(mul(alpha, in), mul(slice_cols(ab, 0, S), out)), slice_cols(ab, S, n_out)});
    color = concat_cols(std::vector<Var<float>>{add(mul(color, in3), mul(slice_cols(cb, 0, S * 3), out3)),
                                                slice_cols(cb, S * 3, n_out * 3)});
  }
  const Var<float> weights = mul(alpha, cumprod_excl_cols(add_scalar(neg(alpha), 1.f + 1e-7f)));  // R x St
  // Per-ray colour sum over samples: weights repeated per channel (R x St*3), times colours, folded by a
  // constant (St*3 x 3) matrix.
  Tensorf rep = Tensorf::Zero(St, St * 3), fold = Tensorf::Zero(St * 3, 3);
  for (Index k = 0; k < St; ++k)
    for (int c = 0; c < 3; ++c) {
      rep(k, k * 3 + c) = 1.f;
      fold(k * 3 + c, c) = 1.f;
    }
  TrainRender tr;
  tr.weight_sum = sum_cols(weights);
  tr.rgb = matmul(mul(matmul(weights, constant(rep)), color), constant(fold));
  if (opt.white_background) tr.rgb = add(tr.rgb, add_scalar(neg(tr.weight_sum), 1.f));
  const Var<float> err = square(add_scalar(rownorm(so.gradient), -1.f));
  tr.eikonal = div(sum(mul(err, constant(relax))), scalar(float(relax.sum()) + 1e-5f));
  return tr;
}

}  // namespace mneu
