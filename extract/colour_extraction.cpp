#include <mneu/extract/colour_extraction.hpp>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

using Eigen::Index;

namespace {

// The fast render's depth differs from the exact one's by a little (grid placement, interpolated
// alphas): pairs within opt.recheck_margin of the depth test's tolerance are rendered again at NeuS's
// own sample distances with the networks at every sample but the lightest (opt.recheck_budget), or by
// the exact sampler. Returns how many.
std::int64_t recheck_borderline(const NeusModel& model, const Tensorf& R, const std::vector<std::pair<Index, float>>& pair,
                                const ColourExtractionOptions& opt, RenderOptions ro, RenderResult& rr) {
  std::vector<Index> near;
  for (std::size_t k = 0; k < pair.size(); ++k)
    if (std::abs(std::abs(rr.depth(Index(k), 0) - pair[k].second) - opt.eps) < opt.recheck_margin) near.push_back(Index(k));
  if (near.empty()) return 0;
  Tensorf Rn(Index(near.size()), 6);
  for (std::size_t j = 0; j < near.size(); ++j) Rn.row(Index(j)) = R.row(near[j]);
  if (opt.recheck_exact) {
    ro.sampler = Sampler::exact;
  } else {
    ro.grid_placement = false;
    ro.refine_budget = opt.recheck_budget;
    ro.termination = opt.recheck_termination;
  }
  ro.progress = opt.recheck_progress;
  const RenderResult ex = render_rays(model, Rn, ro);
  for (std::size_t j = 0; j < near.size(); ++j) {
    rr.depth(near[j], 0) = ex.depth(Index(j), 0);
    rr.rgb.row(near[j]) = ex.rgb.row(Index(j));
  }
  return std::int64_t(near.size());
}

}  // namespace

VisiblePairs visible_pairs(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                           const std::vector<Camera>& cameras, const ColourExtractionOptions& opt) {
  if (V.cols() != 3 || N.rows() != V.rows() || N.cols() != 3)
    throw Error("colour_extraction: V and N must both be #V x 3");
  if (cameras.empty()) throw Error("colour_extraction: no cameras");
  const Index nv = V.rows();
  // Rays of every (vertex, camera) pair that passes the normal and frustum tests, in camera-major order.
  std::vector<std::pair<Index, float>> pair;  // vertex, |p - o|
  std::vector<Eigen::Matrix<float, 1, 6>> rays;
  for (const Camera& cam : cameras) {
    const Eigen::Vector3d o = cam.centre();
    for (Index i = 0; i < nv; ++i) {
      const Eigen::Vector3d p = V.row(i).transpose().cast<double>();
      const Eigen::Vector3d dp = p - o;
      const double dist = dp.norm();
      if (!(dist > 0)) continue;
      const Eigen::Vector3d d = dp / dist;
      if (!(N.row(i).cast<double>().dot(d.transpose()) < 0)) continue;  // normal test
      Eigen::Vector2d px;
      if (!cam.project(p, &px) || px.x() < 0 || px.y() < 0 || px.x() > cam.width - 1 || px.y() > cam.height - 1)
        continue;  // outside the image
      Eigen::Matrix<float, 1, 6> r;
      r << float(o.x()), float(o.y()), float(o.z()), float(d.x()), float(d.y()), float(d.z());
      rays.push_back(r);
      pair.push_back({i, float(dist)});
    }
  }
  Tensorf R(Index(rays.size()), 6);
  for (std::size_t k = 0; k < rays.size(); ++k) R.row(Index(k)) = rays[k];
  RenderOptions ro = opt.render;
  ro.perturb = false;
  RenderResult rr = rays.empty() ? RenderResult{} : render_rays(model, R, ro);
  VisiblePairs vp;
  if (ro.sampler == Sampler::fast && opt.recheck_margin > 0) vp.rechecked = recheck_borderline(model, R, pair, opt, ro, rr);
  std::vector<Index> keep;
  for (std::size_t k = 0; k < pair.size(); ++k)
    if (std::abs(rr.depth(Index(k), 0) - pair[k].second) <= opt.eps) keep.push_back(Index(k));  // depth test
  vp.rays.resize(Index(keep.size()), 6);
  vp.rgb.resize(Index(keep.size()), 3);
  for (std::size_t j = 0; j < keep.size(); ++j) {
    vp.rays.row(Index(j)) = R.row(keep[j]);
    vp.rgb.row(Index(j)) = rr.rgb.row(keep[j]);
    vp.vertex.push_back(pair[std::size_t(keep[j])].first);
    vp.candidate.push_back(std::int64_t(keep[j]));
  }
  vp.candidates = std::int64_t(pair.size());
  return vp;
}

ColourExtraction colour_extraction(const NeusModel& model, const Tensorf& V, const Tensorf& N,
                                   const std::vector<Camera>& cameras, const ColourExtractionOptions& opt) {
  const VisiblePairs vp = visible_pairs(model, V, N, cameras, opt);
  const Index nv = V.rows();
  ColourExtraction out;
  out.pairs = std::int64_t(vp.vertex.size());
  out.rechecked = vp.rechecked;
  out.C = Tensorf::Zero(nv, 4);
  out.views.assign(std::size_t(nv), 0.f);
  for (std::size_t k = 0; k < vp.vertex.size(); ++k) {
    const Index i = vp.vertex[k];
    out.C.row(i).head<3>() += vp.rgb.row(Index(k));
    out.views[std::size_t(i)] += 1.f;
  }
  for (Index i = 0; i < nv; ++i) {
    const float n = out.views[std::size_t(i)];
    if (n > 0) out.C.row(i).head<3>() /= n;
    else out.C.row(i).head<3>().setConstant(opt.fallback);
    out.C(i, 3) = 1.f;
  }
  return out;
}

namespace {

// #pairs x 3 pair colours -> #V x 3 per-vertex means (fallback where no pair).
ad::Var<float> average_per_vertex(const ad::Var<float>& pair_rgb, const VisiblePairs& vp, Index nv, float fallback) {
  using namespace ad;
  std::vector<float> count(std::size_t(nv), 0.f);
  for (Index i : vp.vertex) {
    if (i < 0 || i >= nv) throw Error("colour extraction: a visible pair names vertex " + std::to_string(i) + " of " + std::to_string(nv));
    count[std::size_t(i)] += 1.f;
  }
  Tensorf inv(nv, 3), fb = Tensorf::Zero(nv, 3);
  for (Index i = 0; i < nv; ++i) {
    const float n = count[std::size_t(i)];
    inv.row(i).setConstant(n > 0 ? 1.f / n : 0.f);
    if (n == 0) fb.row(i).setConstant(fallback);
  }
  return add(mul(scatter_add_rows(pair_rgb, vp.vertex, nv), constant(inv)), constant(fb));
}

}  // namespace

ad::Var<float> vertex_colours_frozen(const NeusModel& model, const VisiblePairs& vp, const FrozenRays& fr, Index nv,
                                     float fallback) {
  if (fr.n_rays != Index(vp.vertex.size())) throw Error("vertex_colours_frozen: the cache must hold one ray per visible pair");
  if (vp.vertex.empty()) return ad::constant(Tensorf(Tensorf::Constant(nv, 3, fallback)));
  return average_per_vertex(frozen_colour(model, fr), vp, nv, fallback);
}

ad::Var<float> vertex_colours_taped(const NeusModel& model, const VisiblePairs& vp, Index nv,
                                    const ColourExtractionOptions& opt) {
  if (vp.vertex.empty()) return ad::constant(Tensorf(Tensorf::Constant(nv, 3, opt.fallback)));
  RenderOptions ro = opt.render;
  ro.perturb = false;
  ro.sampler = Sampler::exact;  // the taped reference: every sample on the tape
  return average_per_vertex(render_rays_train(model, vp.rays, ro, 0).rgb, vp, nv, opt.fallback);
}

}  // namespace mneu
