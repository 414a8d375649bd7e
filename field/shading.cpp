// field/shading.cpp: render_core's front-to-back walk over one chunk of rays (see shading.hpp).
#include <mneu/field/shading.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include <mneu/field/ray_samples.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/render_core.hpp>
#include <mneu/field/surface_bound.hpp>

namespace mneu {

using Eigen::Index;

namespace {

constexpr int kShadingWindow = 8;  // columns one round resolves per ray (pruned mode)

// Everything render_core needs at warped sample points: sdf, gradient in posed space (J^T grad_src),
// colour (0 where the warp marks the point empty); rows `rows` of pts and dirs.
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
  sv.feature.resize(0, 0);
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

class Walk {
 public:
  Walk(const NeusModel& model, const Tensorf& rays, const RaySamples& rs, const RenderOptions& opt,
       const ShadingOptions& so, ShadedChunk& c)
      : model_(model), opt_(opt), so_(so), c_(c) {
    c.R = rays.rows();
    c.S = rs.z.cols();
    n_out_ = rs.z_out.cols();
    c.St = c.S + n_out_;
    c.rays = rays;
    inv_s_ = std::clamp(model.inv_s(), 1e-6f, 1e6f);
    const float sample_dist = 2.f / float(opt.n_samples);
    ray::dists_and_mids(rs.z, sample_dist, dist_, mid_);
    c.points = ray::points_at(rays, mid_);
    c.dirs = ray::repeat_dirs(rays, c.S);
    c.gradient.resize(c.R * c.S, 3);
    c.inside.resize(std::size_t(c.R * c.S));
    for (Index i = 0; i < c.R * c.S; ++i) c.inside[std::size_t(i)] = c.points.row(i).norm() < 1.f ? 1 : 0;
    if (n_out_ > 0) {
      const Tensorf feed = ray::background_feed(rs.z, rs.z_out);
      ray::dists_and_mids(feed, sample_dist, dist_b_, mid_b_);
    }
    const std::size_t cols = std::size_t(c.R * c.St);
    c.alpha = Tensorf::Zero(c.R, c.St);
    c.weight = Tensorf::Zero(c.R, c.St);
    c.zmid.resize(c.R, c.St);
    c.colour = Tensorf::Zero(c.R * c.St, 3);
    c.state.assign(cols, 0);
    c.network.assign(cols, 0);
    c.coloured.assign(cols, 0);
    empty_.assign(cols, 0);
    for (Index r = 0; r < c.R; ++r)
      for (Index k = 0; k < c.St; ++k) {
        c.zmid(r, k) = k < c.S ? mid_(r, k) : mid_b_(r, k);
        c.network[col(r, k)] = k < c.S && (n_out_ == 0 || c.inside[std::size_t(r * c.S + k)]);
      }
    if (so.prune && so.bound && !opt.warp) mark_empty(rs);
    z_ = rs.z;
    zsdf_ = rs.sdf;
    zstate_.resize(std::size_t(c.R * c.S));
    for (Index i = 0; i < c.R * c.S; ++i) zstate_[std::size_t(i)] = std::isfinite(zsdf_.data()[i]) ? 1 : 0;
  }

  void run() {
    pos_.assign(std::size_t(c_.R), 0);
    T_.assign(std::size_t(c_.R), 1.f);
    c_.end.assign(std::size_t(c_.R), int(c_.St));
    chosen_.assign(c_.state.size(), 0);
    walk();
    // Interpolated alphas may stop a ray early (or late); once refined, a ray whose exact transmittance
    // is still above the termination walks on from where it stopped.
    for (int round = 0; so_.prune && refine() && round < 16; ++round) walk();
    c_.transmittance.resize(c_.R, 1);
    for (Index r = 0; r < c_.R; ++r) c_.transmittance(r, 0) = T_[std::size_t(r)];
    if (so_.colours && !opt_.warp) colour();
  }

 private:
  std::size_t col(Index r, Index k) const { return std::size_t(r * c_.St + k); }

  // Inner samples whose alpha is provably the empty alpha: a lower bound on the sdf at the sample (the
  // grid's, or one from an evaluated placement sample at either end of its interval) and the gradient
  // bound of its cell.
  void mark_empty(const RaySamples& rs) {
    for (Index r = 0; r < c_.R; ++r) {
      const float dn = c_.rays.row(r).tail<3>().norm();
      for (Index k = 0; k < c_.S; ++k) {
        if (!c_.network[col(r, k)]) continue;
        const Eigen::Vector3f p = c_.points.row(r * c_.S + k).transpose();
        float lo, hi, L;
        so_.bound->bounds(p, &lo, &hi, &L);
        if (!std::isfinite(L)) continue;
        const float reach = L * dn * dist_(r, k) * 0.5f;  // from an interval end to the mid-point
        if (std::isfinite(rs.sdf(r, k))) lo = std::max(lo, rs.sdf(r, k) - reach);
        if (k + 1 < c_.S && std::isfinite(rs.sdf(r, k + 1))) lo = std::max(lo, rs.sdf(r, k + 1) - reach);
        empty_[col(r, k)] = neus::sample_alpha_empty(lo, L * dn, dist_(r, k), inv_s_, opt_.cos_anneal_ratio) ? 1 : 0;
      }
    }
  }

  // Rounds over the chunk's rays, front to back, each resolving what it can and batching what it needs.
  void walk() {
    for (;;) {
      Requests q;
      for (Index r = 0; r < c_.R; ++r) advance(r, pos_[std::size_t(r)], T_[std::size_t(r)], q);
      if (q.net.empty() && q.bg.empty() && q.z.empty()) break;
      evaluate_network(q.net);
      evaluate_background(q.bg);
      evaluate_placed(q.z);
    }
  }

  struct Requests {
    std::vector<std::pair<Index, Index>> net, bg, z;  // columns for the networks; placed samples' SDF
  };

  // Whether column k of ray r (a network one) takes its alpha from the placement's SDF values.
  bool interpolated(Index k) const { return so_.prune && k + 1 < c_.S; }
  bool z_known(Index r, Index j) const { return zstate_[std::size_t(r * c_.S + j)] == 1; }

  // The alpha of inner sample k from the SDF at its interval's ends: f(mid) ~ (f_k + f_k+1) / 2 and
  // d . grad f ~ (f_k+1 - f_k) / (z_k+1 - z_k), the derivative of the SDF along the ray.
  // With `entering`, the derivative's sign is taken as a ray entering the surface: NeuS's alpha of a
  // leaving interval is 0, and an interval whose SDF has its minimum inside reads as leaving from its
  // ends while its mid-point may be where the weight is, so refinement ranks samples by this reading.
  float alpha_from_ends(Index r, Index k, bool entering = false) const {
    const float a = zsdf_(r, k), b = zsdf_(r, k + 1), dz = dist_(r, k);
    float tc = dz > 0.f ? (b - a) / dz : 0.f;
    if (entering) tc = -std::abs(tc);
    return neus::sample_alpha((a + b) * 0.5f, tc, dz, inv_s_, opt_.cos_anneal_ratio);
  }

  // Resolves ray r's columns from pos on until one needs an evaluation; requests it and the next few.
  void advance(Index r, Index& pos, float& T, Requests& q) {
    for (; pos < c_.St; ++pos) {
      if (so_.prune && so_.termination > 0 && T < so_.termination) {
        c_.end[std::size_t(r)] = int(pos);
        pos = c_.St;
        return;
      }
      const std::size_t j = col(r, pos);
      if (c_.state[j] == 0) {
        if (empty_[j]) {
          c_.state[j] = 5;
          c_.alpha(r, pos) = neus::empty_alpha();
        } else if (c_.network[j] && interpolated(pos) && z_known(r, pos) && z_known(r, pos + 1)) {
          c_.state[j] = 4;
          c_.alpha(r, pos) = alpha_from_ends(r, pos);
        } else {
          request_from(r, pos, q);
          return;
        }
      }
      c_.weight(r, pos) = c_.alpha(r, pos) * T;
      T = neus::transmit(T, c_.alpha(r, pos));
    }
  }

  // Requests what the next few unresolved columns of ray r from k0 on need (exact mode: all of them).
  void request_from(Index r, Index k0, Requests& q) {
    int asked = 0;
    for (Index k = k0; k < c_.St && (!so_.prune || asked < kShadingWindow); ++k) {
      const std::size_t j = col(r, k);
      if (c_.state[j] != 0 || empty_[j]) continue;
      if (c_.network[j] && interpolated(k)) {
        bool any = false;
        for (Index e : {k, k + 1}) {
          std::uint8_t& z = zstate_[std::size_t(r * c_.S + e)];
          if (z == 0) {
            z = 2;  // requested
            q.z.emplace_back(r, e);
            any = true;
          }
        }
        if (any) ++asked;
        continue;
      }
      (c_.network[j] ? q.net : q.bg).emplace_back(r, k);
      c_.state[j] = 3;  // requested
      ++asked;
    }
  }

  // Per ray, the heaviest network samples are evaluated by the networks (exact alpha, gradient and
  // feature) until the weight left without is at most refine_budget (render) or every sample of weight
  // >= refine_min_weight is, or (with a refine_budget) the weight left is at most it (cache); then the weights are recomputed with the exact alphas. Returns
  // whether a terminated ray's exact transmittance is above the termination again (it is resumed).
  bool refine() {
    std::vector<std::pair<Index, Index>> want;
    std::vector<std::pair<float, Index>> cand;
    for (Index r = 0; r < c_.R; ++r) {
      cand.clear();
      float mass = 0, T = 1.f;
      for (Index k = 0; k < c_.end[std::size_t(r)]; ++k) {
        const std::uint8_t s = c_.state[col(r, k)];
        const float a = c_.alpha(r, k);
        if ((s == 1 || s == 4) && !chosen_[col(r, k)]) {
          const float w = s == 4 ? std::max(a, alpha_from_ends(r, k, true)) * T : c_.weight(r, k);
          cand.emplace_back(w, k);
          mass += w;
        }
        T = neus::transmit(T, a);
      }
      std::sort(cand.begin(), cand.end(), [](const auto& a, const auto& b) { return a.first > b.first || (a.first == b.first && a.second < b.second); });
      for (const auto& [w, k] : cand) {
        const bool enough = so_.colours ? mass <= so_.refine_budget
                                        : w < so_.refine_min_weight || (so_.refine_budget > 0 && mass <= so_.refine_budget);
        if (enough) break;
        chosen_[col(r, k)] = 1;
        mass -= w;
        if (c_.state[col(r, k)] == 4) want.emplace_back(r, k);
      }
    }
    evaluate_network(want);
    bool resumed = false;
    for (Index r = 0; r < c_.R; ++r) {
      float T = 1.f;
      const Index end = c_.end[std::size_t(r)];
      for (Index k = 0; k < end; ++k) {
        c_.weight(r, k) = c_.alpha(r, k) * T;
        T = neus::transmit(T, c_.alpha(r, k));
      }
      T_[std::size_t(r)] = T;
      if (end < c_.St && T >= so_.termination) {
        c_.end[std::size_t(r)] = int(c_.St);
        pos_[std::size_t(r)] = end;
        resumed = true;
      }
    }
    return resumed;
  }

  // SDF-only values at placed samples (the ends of interpolated intervals).
  void evaluate_placed(const std::vector<std::pair<Index, Index>>& want) {
    if (want.empty()) return;
    Tensorf P(Index(want.size()), 3);
    for (std::size_t i = 0; i < want.size(); ++i) {
      const auto [r, j] = want[i];
      for (int ch = 0; ch < 3; ++ch) P(Index(i), ch) = c_.rays(r, ch) + c_.rays(r, 3 + ch) * z_(r, j);
    }
    const Tensorf v = sampling::sdf_at(model_, P, opt_.warp);
    for (std::size_t i = 0; i < want.size(); ++i) {
      const auto [r, j] = want[i];
      zsdf_(r, j) = v(Index(i), 0);
      zstate_[std::size_t(r * c_.S + j)] = 1;
    }
    c_.placement_evaluations += Index(want.size());
  }

  // The SDF network at the requested inner samples. The exact mode evaluates every inner sample of the
  // chunk in one batch, as NeuS does, even those whose value NeuS then discards: the network's float
  // results depend in their last bits on the batch they are computed in, and exact means bit for bit.
  void evaluate_network(const std::vector<std::pair<Index, Index>>& want) {
    if (want.empty()) return;
    const bool full = !so_.prune;
    const Index n = full ? c_.R * c_.S : Index(want.size());
    Tensorf P(full ? 0 : n, 3), D(full ? 0 : n, 3);
    for (Index i = 0; i < (full ? 0 : n); ++i) {
      const Index row = want[std::size_t(i)].first * c_.S + want[std::size_t(i)].second;
      P.row(i) = c_.points.row(row);
      D.row(i) = c_.dirs.row(row);
    }
    const Tensorf& Pe = full ? c_.points : P;
    const Tensorf& De = full ? c_.dirs : D;
    SdfValues sv;
    Tensorf col_w;
    if (opt_.warp) warped_values(model_, Pe, De, *opt_.warp, sv, col_w);
    else sv = model_.sdf_infer(Pe, true, true);
    if (full) {
      c_.gradient = sv.gradient;
      c_.feature = sv.feature;
    } else if (c_.feature.rows() != c_.R * c_.S && sv.feature.cols() > 0) {
      c_.feature.resize(c_.R * c_.S, sv.feature.cols());
    }
    const float a = opt_.cos_anneal_ratio;
    for (std::size_t w = 0; w < want.size(); ++w) {
      const auto [r, k] = want[w];
      const Index row = r * c_.S + k, i = full ? row : Index(w);
      if (!full) {
        c_.gradient.row(row) = sv.gradient.row(i);
        if (sv.feature.cols() > 0) c_.feature.row(row) = sv.feature.row(i);
      }
      const float tc = De.row(i).dot(sv.gradient.row(i));
      c_.alpha(r, k) = neus::sample_alpha(sv.sdf(i, 0), tc, dist_(r, k), inv_s_, a);
      c_.state[col(r, k)] = 1;
      if (opt_.warp) {
        c_.colour.row(r * c_.St + k) = col_w.row(i);
        c_.coloured[col(r, k)] = 1;
      }
    }
    c_.sdf_evaluations += n;
  }

  // The background NeRF at the requested columns of the sorted union of distances (exact mode: at all
  // of them, one batch, as NeuS).
  void evaluate_background(const std::vector<std::pair<Index, Index>>& want) {
    if (want.empty()) return;
    const bool full = !so_.prune;
    const Index n = full ? c_.R * c_.St : Index(want.size());
    Tensorf P(n, 3), D(n, 3);
    auto put = [&](Index i, Index r, Index k) {
      for (int ch = 0; ch < 3; ++ch) {
        P(i, ch) = c_.rays(r, ch) + c_.rays(r, 3 + ch) * mid_b_(r, k);
        D(i, ch) = c_.rays(r, 3 + ch);
      }
    };
    if (full) {
      for (Index r = 0; r < c_.R; ++r)
        for (Index k = 0; k < c_.St; ++k) put(r * c_.St + k, r, k);
    } else {
      for (Index i = 0; i < n; ++i) put(i, want[std::size_t(i)].first, want[std::size_t(i)].second);
    }
    const BackgroundValues bv = model_.background_infer(P, D);
    for (std::size_t w = 0; w < want.size(); ++w) {
      const auto [r, k] = want[w];
      const Index i = full ? r * c_.St + k : Index(w);
      c_.alpha(r, k) = neus::background_alpha(bv.alpha(i, 0), dist_b_(r, k));
      c_.colour.row(r * c_.St + k) = bv.rgb.row(i);
      c_.coloured[col(r, k)] = 1;
      c_.state[col(r, k)] = 2;
    }
    c_.background_evaluations += n;
  }

  // The colour network at the evaluated network samples (pruned: those heavy enough; exact: at every
  // inner sample of the chunk, one batch, as NeuS).
  void colour() {
    std::vector<std::pair<Index, Index>> want;
    for (Index r = 0; r < c_.R; ++r)
      for (Index k = 0; k < c_.S; ++k)
        if (c_.state[col(r, k)] == 1 && (!so_.prune || chosen_[col(r, k)])) want.emplace_back(r, k);
    if (want.empty()) return;
    const bool full = !so_.prune;
    const Index n = full ? c_.R * c_.S : Index(want.size());
    Tensorf P(full ? 0 : n, 3), N(full ? 0 : n, 3), D(full ? 0 : n, 3), F(full ? 0 : n, c_.feature.cols());
    for (Index i = 0; i < (full ? 0 : n); ++i) {
      const Index row = want[std::size_t(i)].first * c_.S + want[std::size_t(i)].second;
      P.row(i) = c_.points.row(row);
      N.row(i) = c_.gradient.row(row);
      D.row(i) = c_.dirs.row(row);
      F.row(i) = c_.feature.row(row);
    }
    const Tensorf rgb = full ? model_.color_infer(c_.points, c_.gradient, c_.dirs, c_.feature) : model_.color_infer(P, N, D, F);
    for (std::size_t w = 0; w < want.size(); ++w) {
      const auto [r, k] = want[w];
      c_.colour.row(r * c_.St + k) = rgb.row(full ? r * c_.S + k : Index(w));
      c_.coloured[col(r, k)] = 1;
    }
    c_.colour_evaluations += n;
  }

  const NeusModel& model_;
  const RenderOptions& opt_;
  const ShadingOptions& so_;
  ShadedChunk& c_;
  Index n_out_ = 0;
  float inv_s_ = 1;
  Tensorf dist_, mid_, dist_b_, mid_b_;
  std::vector<std::uint8_t> empty_;   // per column: provably the empty alpha
  std::vector<std::uint8_t> chosen_;  // per column: refined (evaluated and coloured), pruned mode
  std::vector<Index> pos_;            // per ray: the next column the walk resolves
  std::vector<float> T_;              // per ray: transmittance before that column
  Tensorf z_, zsdf_;                  // placed distances and the SDF there (NaN: not evaluated)
  std::vector<std::uint8_t> zstate_;  // per placed sample: 1 known, 2 requested, 0 not
};

}  // namespace

ShadedChunk shade(const NeusModel& model, const Tensorf& rays, const RaySamples& rs, const RenderOptions& opt,
                  const ShadingOptions& so) {
  ShadedChunk c;
  Walk w(model, rays, rs, opt, so, c);
  w.run();
  return c;
}

}  // namespace mneu
