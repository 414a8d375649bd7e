// field/sampling.cpp: NeuS's sample placement (see sampling.hpp), with the evaluations a surface bound
// proves unnecessary skipped.
#include <mneu/field/sampling.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <mneu/core/error.hpp>
#include <mneu/core/random.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/ray_samples.hpp>
#include <mneu/field/render_core.hpp>
#include <mneu/field/surface_bound.hpp>

namespace mneu::sampling {

using Eigen::Index;

namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();
// Past this transmittance every up-sampling weight is below half an ulp of 1e-5 (4.5e-13) for the rest
// of the ray (the transmittance grows by at most a factor 1 + 1e-7 per interval).
constexpr float kSpent = 1e-13f;
// Unresolved intervals whose values one round requests per ray (a few past the first: a crossing
// spends the transmittance within two or three intervals).
constexpr int kPlacementWindow = 8;

// One chunk's samples, per ray: distances, SDF values where known, bounds where not.
class Placement {
 public:
  Placement(const NeusModel& model, const Tensorf& rays, const SurfaceBound* bound, const PointWarp* warp, int cap,
            bool grid_values)
      : model_(model), rays_(rays), bound_(bound), warp_(warp), R_(rays.rows()), cap_(cap),
        grid_values_(grid_values && bound) {
    z_.assign(std::size_t(R_ * cap), 0.f);
    s_ = lo_ = hi_ = z_;
    known_.assign(z_.size(), 0);
  }

  void start(const Tensorf& z0) {
    n_ = int(z0.cols());
    for (Index r = 0; r < R_; ++r)
      for (int k = 0; k < n_; ++k) set_new(r, k, z0(r, k));
  }

  // Weights of every interval at inv_s (R x (n - 1)), evaluating only the values they depend on.
  Tensorf weigh(float inv_s) {
    Tensorf w = Tensorf::Zero(R_, n_ - 1);
    std::vector<int> pos(std::size_t(R_), 0);
    std::vector<float> T(std::size_t(R_), 1.f);
    for (;;) {
      std::vector<std::pair<Index, int>> want;
      for (Index r = 0; r < R_; ++r) advance(r, inv_s, pos[std::size_t(r)], T[std::size_t(r)], w, want);
      if (want.empty()) return w;
      evaluate(want);
    }
  }

  // Inserts n_new distances per ray (R x n_new), sorted into place (stable: existing samples first on
  // ties, as torch.sort of cat([z, z_new]) keeps them in practice), their values unknown.
  void insert(const Tensorf& z_new) {
    const int m = int(z_new.cols()), total = n_ + m;
    std::vector<int> idx(static_cast<std::size_t>(total));
    std::vector<float> all(static_cast<std::size_t>(total));
    Placement tmp_holder = *this;  // old values, read while rewriting in place
    for (Index r = 0; r < R_; ++r) {
      for (int k = 0; k < n_; ++k) all[std::size_t(k)] = z(r, k);
      for (int k = 0; k < m; ++k) all[std::size_t(n_ + k)] = z_new(r, k);
      std::iota(idx.begin(), idx.end(), 0);
      std::stable_sort(idx.begin(), idx.end(), [&](int a, int b) { return all[std::size_t(a)] < all[std::size_t(b)]; });
      for (int k = 0; k < total; ++k) {
        const int from = idx[std::size_t(k)];
        if (from < n_) {
          const std::size_t a = at(r, k), b = tmp_holder.at(r, from);
          z_[a] = tmp_holder.z_[b];
          s_[a] = tmp_holder.s_[b];
          lo_[a] = tmp_holder.lo_[b];
          hi_[a] = tmp_holder.hi_[b];
          known_[a] = tmp_holder.known_[b];
        } else {
          set_new(r, k, all[std::size_t(from)]);
        }
      }
    }
    n_ = total;
  }

  RaySamples result() const {
    RaySamples rs;
    rs.z.resize(R_, n_);
    rs.sdf.resize(R_, n_);
    for (Index r = 0; r < R_; ++r)
      for (int k = 0; k < n_; ++k) {
        rs.z(r, k) = z(r, k);
        rs.sdf(r, k) = exact(r, k) ? s_[at(r, k)] : std::numeric_limits<float>::quiet_NaN();
      }
    rs.evaluated = evaluated_;
    return rs;
  }

  int count() const { return n_; }
  float z(Index r, int k) const { return z_[at(r, k)]; }

 private:
  std::size_t at(Index r, int k) const { return std::size_t(r) * std::size_t(cap_) + std::size_t(k); }

  void set_new(Index r, int k, float zv) {
    const std::size_t a = at(r, k);
    z_[a] = zv;
    known_[a] = 0;
    lo_[a] = -kInf;
    hi_[a] = kInf;
    if (bound_) bound_->bounds(point(r, zv), &lo_[a], &hi_[a], nullptr);
  }

  Eigen::Vector3f point(Index r, float zv) const {
    return Eigen::Vector3f(rays_(r, 0) + rays_(r, 3) * zv, rays_(r, 1) + rays_(r, 4) * zv, rays_(r, 2) + rays_(r, 5) * zv);
  }

  float radius(Index r, int k) const {
    float s = 0;
    for (int c = 0; c < 3; ++c) {
      const float x = rays_(r, c) + rays_(r, 3 + c) * z(r, k);
      s += x * x;
    }
    return std::sqrt(s);
  }

  float cosine(Index r, int k) const {  // up_sample's cos of interval k (values known)
    return (s_[at(r, k + 1)] - s_[at(r, k)]) / (z(r, k + 1) - z(r, k) + 1e-5f);
  }

  bool exact(Index r, int k) const { return known_[at(r, k)] == 1; }
  bool has(Index r, int k) const { return known_[at(r, k)] == 1 || known_[at(r, k)] == 3; }
  bool deps_known(Index r, int k) const { return (k == 0 || has(r, k - 1)) && has(r, k) && has(r, k + 1); }

  // up_sample's alpha of interval k, with every value it reads known (the reference's expression).
  float alpha_exact(Index r, int k, float inv_s) const {
    const bool inside = radius(r, k) < 1.f || radius(r, k + 1) < 1.f;
    float c = std::min(k == 0 ? 0.f : cosine(r, k - 1), cosine(r, k));
    c = std::clamp(c, -1e3f, 0.f) * (inside ? 1.f : 0.f);
    const float dist = z(r, k + 1) - z(r, k), mid = (s_[at(r, k)] + s_[at(r, k + 1)]) * 0.5f;
    return neus::interval_alpha(mid - c * dist * 0.5f, mid + c * dist * 0.5f, inv_s);
  }

  float lower(Index r, int k) const { return exact(r, k) ? s_[at(r, k)] : lo_[at(r, k)]; }
  float upper(Index r, int k) const { return exact(r, k) ? s_[at(r, k)] : hi_[at(r, k)]; }

  // True when interval k's alpha is empty_alpha() for every value the bounds allow.
  bool provably_empty(Index r, int k, float inv_s) const {
    if (!bound_) return false;
    const float lk = lower(r, k), lk1 = lower(r, k + 1);
    if (!(lk > -kInf) || !(lk1 > -kInf)) return false;
    const float mid_lo = (lk + lk1) * 0.5f, dist = z(r, k + 1) - z(r, k);
    float c_lo = 0.f;
    if (radius(r, k) < 1.f || radius(r, k + 1) < 1.f) {
      c_lo = (lk1 - upper(r, k)) / (dist + 1e-5f);
      if (k > 0) c_lo = std::min(c_lo, (lk - upper(r, k - 1)) / (z(r, k) - z(r, k - 1) + 1e-5f));
      if (!(c_lo > -kInf)) return false;
      c_lo = std::clamp(c_lo, -1e3f, 0.f);
    }
    return (mid_lo + c_lo * dist * 0.5f) * inv_s >= neus::kSaturatedArg;
  }

  void request(Index r, int k, std::vector<std::pair<Index, int>>& want) {
    for (int j = std::max(k - 1, 0); j <= k + 1; ++j)
      if (!known_[at(r, j)]) {
        known_[at(r, j)] = 2;  // requested this round (evaluate() sets 1)
        want.emplace_back(r, j);
      }
  }

  // Resolves intervals of ray r from `pos` on until one needs values, which it requests (with those of
  // the next few unresolved intervals); returns with pos at that interval.
  void advance(Index r, float inv_s, int& pos, float& T, Tensorf& w, std::vector<std::pair<Index, int>>& want) {
    for (; pos < n_ - 1; ++pos) {
      if (T < kSpent) {  // w + 1e-5 is exactly 1e-5 from here on: the weights may stay 0
        pos = n_ - 1;
        return;
      }
      float a;
      if (deps_known(r, pos)) {
        a = alpha_exact(r, pos, inv_s);
      } else if (provably_empty(r, pos, inv_s)) {
        a = neus::empty_alpha();
      } else {
        int asked = 0;
        for (int k = pos; k < n_ - 1 && asked < (bound_ ? kPlacementWindow : n_); ++k)
          if (!(deps_known(r, k) || provably_empty(r, k, inv_s))) {
            request(r, k, want);
            ++asked;
          }
        return;
      }
      w(r, pos) = a * T;
      T = neus::transmit(T, a);
    }
  }

  // The requested values: the network's, or with grid values the bound's interpolation where the
  // grid has one (marked 3: placement reads it, lower/upper bounds and the result do not).
  void evaluate(std::vector<std::pair<Index, int>> want) {
    if (grid_values_) {
      std::size_t n = 0;
      for (const auto& [r, k] : want) {
        const std::size_t a = at(r, k);
        const float g = bound_->interpolate(point(r, z(r, k)));
        if (std::isnan(g)) {
          want[n++] = {r, k};
        } else {
          s_[a] = g;
          known_[a] = 3;
        }
      }
      want.resize(n);
      if (want.empty()) return;
    }
    Tensorf P(Index(want.size()), 3);
    for (std::size_t i = 0; i < want.size(); ++i) {
      const Eigen::Vector3f p = point(want[i].first, z(want[i].first, want[i].second));
      for (int c = 0; c < 3; ++c) P(Index(i), c) = p[c];  // (element-wise: GCC 12 warns on a packet path)
    }
    const Tensorf v = sdf_at(model_, P, warp_);
    for (std::size_t i = 0; i < want.size(); ++i) {
      const std::size_t a = at(want[i].first, want[i].second);
      s_[a] = v(Index(i), 0);
      known_[a] = 1;
    }
    evaluated_ += std::int64_t(want.size());
  }

  const NeusModel& model_;
  const Tensorf& rays_;
  const SurfaceBound* bound_;
  const PointWarp* warp_;
  Index R_;
  int cap_, n_ = 0;
  std::vector<float> z_, s_, lo_, hi_;
  bool grid_values_;
  std::vector<std::uint8_t> known_;  // 0 unknown, 2 requested, 1 evaluated, 3 the grid's value
  std::int64_t evaluated_ = 0;
};

// NeRF's sample_pdf with det = True on one ray's bins: n_new distances from the weights w (S - 1).
void inverse_cdf(const Placement& pl, Index r, const Tensorf& w, const std::vector<float>& u, Tensorf& out) {
  const int S = pl.count();
  std::vector<float> cdf(static_cast<std::size_t>(S));
  float total = 0;
  for (int k = 0; k + 1 < S; ++k) total += w(r, k) + 1e-5f;
  cdf[0] = 0;
  float acc = 0;
  for (int k = 0; k + 1 < S; ++k) {
    acc += (w(r, k) + 1e-5f) / total;
    cdf[std::size_t(k) + 1] = acc;
  }
  for (std::size_t j = 0; j < u.size(); ++j) {
    const int ind = int(std::upper_bound(cdf.begin(), cdf.end(), u[j]) - cdf.begin());  // searchsorted right
    const int below = std::max(0, ind - 1), above = std::min(S - 1, ind);
    float denom = cdf[std::size_t(above)] - cdf[std::size_t(below)];
    if (denom < 1e-5f) denom = 1.f;
    const float t = (u[j] - cdf[std::size_t(below)]) / denom;
    out(r, Index(j)) = pl.z(r, below) + t * (pl.z(r, above) - pl.z(r, below));
  }
}

}  // namespace

std::vector<float> linspace(float a, float b, int n) {
  std::vector<float> v(std::size_t(std::max(n, 0)));
  if (n == 1) {
    v[0] = a;
    return v;
  }
  const float step = (b - a) / float(n - 1);
  for (int i = 0; i < n; ++i) v[std::size_t(i)] = i < n / 2 ? a + step * float(i) : b - step * float(n - 1 - i);
  return v;
}

JitterStream::JitterStream(std::uint64_t seed, std::uint64_t chunk)
    : s(seed * kSplitmixGamma ^ (chunk + 1) * 0xD1B54A32D192ED03ull) {}

double JitterStream::next() { return unit_double(splitmix64_next(s)); }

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

namespace {

// The n_samples uniform distances of each ray between near and far (jittered in training), and far.
Tensorf uniform_samples(const Tensorf& rays, int S, bool perturb, JitterStream& rng, Tensorf& far) {
  const Index R = rays.rows();
  const std::vector<float> lin = linspace(0.f, 1.f, S);
  Tensorf z(R, S);
  far.resize(R, 1);
  for (Index r = 0; r < R; ++r) {
    const Eigen::Vector3f o = rays.row(r).head<3>().transpose(), d = rays.row(r).tail<3>().transpose();
    const float a = d.squaredNorm(), b = 2.f * o.dot(d);
    const float mid = 0.5f * (-b) / a, near = mid - 1.f;
    far(r, 0) = mid + 1.f;
    const float t = perturb ? float(rng.next()) - 0.5f : 0.f;
    for (int k = 0; k < S; ++k) z(r, k) = near + (far(r, 0) - near) * lin[std::size_t(k)] + t * 2.f / float(S);
  }
  return z;
}

// render_core_outside's distances beyond the sphere: far / linspace(1e-3, 1 - 1 / (n + 1)), reversed.
Tensorf background_samples(const Tensorf& far, int n_out, int S, bool perturb, JitterStream& rng) {
  // The end point is computed in double, as Python does before torch.linspace sees it.
  const std::vector<float> base = linspace(1e-3f, float(1.0 - 1.0 / (double(n_out) + 1.0)), n_out);
  const Index R = far.rows();
  Tensorf z_out(R, n_out);
  std::vector<float> zo(static_cast<std::size_t>(n_out));
  for (Index r = 0; r < R; ++r) {
    for (int k = 0; k < n_out; ++k) {
      const std::size_t q = std::size_t(k);
      if (perturb) {
        const float lo = k == 0 ? base[0] : 0.5f * (base[q] + base[q - 1]);
        const float hi = k + 1 == n_out ? base[q] : 0.5f * (base[q] + base[q + 1]);
        zo[q] = lo + (hi - lo) * float(rng.next());
      } else {
        zo[q] = base[q];
      }
    }
    for (int k = 0; k < n_out; ++k) z_out(r, k) = far(r, 0) / zo[std::size_t(n_out - 1 - k)] + 1.f / float(S);
  }
  return z_out;
}

}  // namespace

namespace {

RaySamples place_with(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, int n_out,
                      const SurfaceBound* bound, std::uint64_t seed, std::uint64_t chunk_index, int n_imp) {
  const int S = opt.n_samples;
  JitterStream rng(seed, chunk_index);
  Tensorf far;
  const Tensorf z0 = uniform_samples(rays, S, opt.perturb, rng, far);
  Tensorf z_out = n_out > 0 ? background_samples(far, n_out, S, opt.perturb, rng) : Tensorf();
  if (opt.up_sample_steps > 0 && n_imp % opt.up_sample_steps != 0)
    throw Error("sampler: " + std::to_string(n_imp) + " up-sampled samples are not a multiple of the " +
                std::to_string(opt.up_sample_steps) + " up-sampling steps");
  const bool up = n_imp > 0 && opt.up_sample_steps > 0;
  Placement pl(model, rays, opt.warp ? nullptr : bound, opt.warp, S + (up ? n_imp : 0), opt.grid_placement);
  pl.start(z0);
  if (up) {
    const int per = n_imp / opt.up_sample_steps;
    const std::vector<float> u = linspace(0.5f / float(per), 1.f - 0.5f / float(per), per);
    for (int i = 0; i < opt.up_sample_steps; ++i) {
      const Tensorf w = pl.weigh(64.f * float(1 << i));
      Tensorf z_new(rays.rows(), per);
      for (Index r = 0; r < rays.rows(); ++r) inverse_cdf(pl, r, w, u, z_new);
      pl.insert(z_new);  // the last round's samples need no value
    }
  }
  RaySamples rs = pl.result();
  rs.z_out = std::move(z_out);
  return rs;
}

// Ray r rendered on the grid's interpolated values at its placed samples z (the shading's alphas from
// interval ends, at the model's inv_s; inner samples only): its depth and weight sum, and, with
// `check`, whether it passes near a surface the grid does not settle: while the transmittance is above
// t_min, a positive local minimum of the grid's SDF along the ray where the bound allows the surface
// (lower bound <= 0), as where a ray grazes past a part or the grid rounds a thin one off. There the
// network may absorb weight the grid shows none of, and the sample count changes the render.
struct GridRay {
  Eigen::Vector2f depth_ws;
  bool near_miss = false;
};
GridRay grid_render(const Tensorf& rays, Index r, const Tensorf& z, const SurfaceBound& bound, float inv_s, float a,
                    bool check, float t_min) {
  const Index S = z.cols();
  const Eigen::Vector3f o = rays.row(r).head<3>().transpose(), d = rays.row(r).tail<3>().transpose();
  std::vector<float> g(static_cast<std::size_t>(S));
  for (Index k = 0; k < S; ++k) {
    const float v = bound.interpolate(o + d * z(r, k));
    g[std::size_t(k)] = std::isnan(v) ? 1.f : v;  // outside the grid the value is unknown; the surface lies inside it: empty
  }
  GridRay out;
  float T = 1.f, depth = 0.f, ws = 0.f;
  for (Index k = 0; k + 1 < S; ++k) {
    // Sample k + 1, a local minimum, is checked with the transmittance in front of interval k.
    if (check && T <= t_min) check = false;
    const float f0 = g[std::size_t(k)], f1 = g[std::size_t(k + 1)];
    if (check && k + 2 < S && f1 > 0.f && f1 < f0 && f1 <= g[std::size_t(k + 2)]) {
      float lo, hi;
      if (bound.bounds(o + d * z(r, k + 1), &lo, &hi, nullptr) && lo <= 0.f) {
        out.near_miss = true;
        check = false;
      }
    }
    const float dz = z(r, k + 1) - z(r, k);
    const float alpha = neus::sample_alpha((f0 + f1) * 0.5f, dz > 0.f ? (f1 - f0) / dz : 0.f, dz, inv_s, a);
    const float w = alpha * T;
    ws += w;
    depth += w * (z(r, k) + 0.5f * dz);
    T = neus::transmit(T, alpha);
  }
  out.depth_ws = {depth, ws};
  return out;
}

// a's rays, then b's (the same columns).
RaySamples append_rows(const RaySamples& a, const RaySamples& b) {
  auto stack = [](const Tensorf& x, const Tensorf& y) {
    Tensorf out(x.rows() + y.rows(), x.cols());
    out.topRows(x.rows()) = x;
    out.bottomRows(y.rows()) = y;
    return out;
  };
  RaySamples out;
  out.z = stack(a.z, b.z);
  out.sdf = stack(a.sdf, b.sdf);
  if (a.z_out.cols() > 0) out.z_out = stack(a.z_out, b.z_out);
  return out;
}

RaySamples rows_of(const RaySamples& rs, const std::vector<Index>& rows) {
  RaySamples out;
  out.z.resize(Index(rows.size()), rs.z.cols());
  out.sdf.resize(Index(rows.size()), rs.sdf.cols());
  if (rs.z_out.cols() > 0) out.z_out.resize(Index(rows.size()), rs.z_out.cols());
  for (std::size_t i = 0; i < rows.size(); ++i) {
    out.z.row(Index(i)) = rs.z.row(rows[i]);
    out.sdf.row(Index(i)) = rs.sdf.row(rows[i]);
    if (rs.z_out.cols() > 0) out.z_out.row(Index(i)) = rs.z_out.row(rows[i]);
  }
  return out;
}

}  // namespace

RaySamples place(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, int n_out,
                 const SurfaceBound* bound, std::uint64_t seed, std::uint64_t chunk_index) {
  return place_with(model, rays, opt, n_out, bound, seed, chunk_index, opt.n_importance);
}

std::vector<PlacedPart> place_parts(const NeusModel& model, const Tensorf& rays, const RenderOptions& opt, int n_out,
                                    const SurfaceBound* bound, std::uint64_t seed, std::uint64_t chunk_index) {
  const Index R = rays.rows();
  std::vector<PlacedPart> parts;
  const bool grid = bound && !opt.warp && opt.grid_placement && opt.up_sample_steps > 0 && opt.n_importance > 0 && R > 0;
  if (!grid) {  // one part, every ray in order
    PlacedPart& p = parts.emplace_back();
    p.rows.resize(std::size_t(R));
    std::iota(p.rows.begin(), p.rows.end(), Index(0));
    p.rs = place_with(model, rays, opt, n_out, bound, seed, chunk_index, opt.n_importance);
    return parts;
  }
  const bool fewer = opt.fast_importance > 0 && opt.fast_importance < opt.n_importance;
  RaySamples full = place_with(model, rays, opt, n_out, bound, seed, chunk_index, opt.n_importance);
  RaySamples few = fewer ? place_with(model, rays, opt, n_out, bound, seed, chunk_index, opt.fast_importance) : RaySamples{};
  const float inv_s = std::clamp(model.inv_s(), 1e-6f, 1e6f);
  std::vector<Index> ok, need, unsettled;
  for (Index r = 0; r < R; ++r) {
    const GridRay b = grid_render(rays, r, full.z, *bound, inv_s, opt.cos_anneal_ratio, true, opt.fast_check);
    if (b.near_miss) {
      unsettled.push_back(r);
      continue;
    }
    bool same = false;
    if (fewer) {
      const GridRay a = grid_render(rays, r, few.z, *bound, inv_s, opt.cos_anneal_ratio, false, 0.f);
      same = (a.depth_ws - b.depth_ws).cwiseAbs().maxCoeff() <= opt.fast_check;
    }
    (same ? ok : need).push_back(r);
  }
  std::int64_t evaluated = few.evaluated + full.evaluated;
  if (!ok.empty()) parts.push_back({ok, ok.size() == std::size_t(R) ? std::move(few) : rows_of(few, ok), 0});
  if (!need.empty() || !unsettled.empty()) {
    // NeuS's count: the grid's placement of `need`, then NeuS's own distances from the network's values
    // for the rays the grid does not settle; one part, so that they are shaded in the same batches.
    PlacedPart p{need, need.size() == std::size_t(R) ? std::move(full) : rows_of(full, need), Index(unsettled.size())};
    if (!unsettled.empty()) {
      RenderOptions net = opt;
      net.grid_placement = false;
      const RaySamples rs = place_with(model, ray::rows_of(rays, unsettled), net, n_out, bound, seed, chunk_index, opt.n_importance);
      evaluated += rs.evaluated;
      p.rs = need.empty() ? rs : append_rows(p.rs, rs);
      p.rows.insert(p.rows.end(), unsettled.begin(), unsettled.end());
    }
    parts.push_back(std::move(p));
  }
  for (PlacedPart& p : parts) p.rs.evaluated = 0;
  parts[0].rs.evaluated = evaluated;  // every placement's network evaluations, counted once
  return parts;
}

}  // namespace mneu::sampling
