// extract/masked_colours.cpp: colour extraction with a real scene's masks, on top of the camera-list
// functions: runs of cameras without a mask go to them together, each masked camera alone with the
// vertices inside its mask.
#include <mneu/extract/masked_colours.hpp>

#include <functional>

#include <mneu/core/error.hpp>

namespace mneu {

using Eigen::Index;

namespace {

bool any_mask(const CameraSet& cs) {
  for (std::size_t i = 0; i < cs.cameras.size(); ++i)
    if (cs.has_mask(i)) return true;
  return false;
}

// The vertices of V that camera i sees inside its mask (projection in front of the camera).
std::vector<Index> in_mask(const CameraSet& cs, std::size_t i, const Tensorf& V) {
  std::vector<Index> idx;
  Eigen::Vector2d px;
  for (Index v = 0; v < V.rows(); ++v)
    if (cs.cameras[i].project(V.row(v).transpose().cast<double>(), &px) && cs.in_mask(i, px)) idx.push_back(v);
  return idx;
}

Tensorf rows(const Tensorf& A, const std::vector<Index>& idx) {
  Tensorf B(Index(idx.size()), A.cols());
  for (std::size_t k = 0; k < idx.size(); ++k) B.row(Index(k)) = A.row(idx[k]);
  return B;
}

// f(V_g, N_g, cameras_g, vertex map or nullptr for the identity), for each group of cameras in order;
// progress (if any) after each group, in cameras.
template <class F>
void for_each_group(const CameraSet& cs, const Tensorf& V, const Tensorf& N,
                    const std::function<void(std::int64_t, std::int64_t)>& progress, F&& f) {
  if (cs.cameras.empty()) throw Error("colour extraction", "camera set" + (cs.dir.empty() ? "" : " " + cs.dir), "no cameras");
  if (V.cols() != 3 || N.rows() != V.rows() || N.cols() != 3) throw Error("colour_extraction: V and N must both be #V x 3");
  const std::size_t n = cs.cameras.size();
  for (std::size_t i = 0; i < n;) {
    if (!cs.has_mask(i)) {
      std::size_t j = i;
      while (j < n && !cs.has_mask(j)) ++j;
      f(V, N, std::vector<Camera>(cs.cameras.begin() + std::ptrdiff_t(i), cs.cameras.begin() + std::ptrdiff_t(j)), nullptr);
      i = j;
    } else {
      const std::vector<Index> idx = in_mask(cs, i, V);
      if (!idx.empty()) f(rows(V, idx), rows(N, idx), std::vector<Camera>{cs.cameras[i]}, &idx);
      ++i;
    }
    if (progress) progress(std::int64_t(i), std::int64_t(n));
  }
}

}  // namespace

std::vector<std::vector<Index>> vertices_in_masks(const CameraSet& cs, const Tensorf& V) {
  std::vector<std::vector<Index>> out(cs.cameras.size());
  for (std::size_t i = 0; i < cs.cameras.size(); ++i) out[i] = in_mask(cs, i, V);
  return out;
}

VisiblePairs visible_pairs(const NeusModel& model, const Tensorf& V, const Tensorf& N, const CameraSet& cs,
                           const ColourExtractionOptions& opt) {
  if (!any_mask(cs)) return visible_pairs(model, V, N, cs.cameras, opt);
  std::vector<VisiblePairs> parts;
  std::vector<std::vector<Index>> owned;  // per part: its vertex map, empty for the identity
  Index total = 0;
  ColourExtractionOptions inner = opt;
  inner.render.progress = nullptr;
  inner.recheck_progress = nullptr;
  for_each_group(cs, V, N, opt.render.progress, [&](const Tensorf& Vg, const Tensorf& Ng, const std::vector<Camera>& cams, const std::vector<Index>* map) {
    parts.push_back(visible_pairs(model, Vg, Ng, cams, inner));
    owned.push_back(map ? *map : std::vector<Index>{});
    total += Index(parts.back().vertex.size());
  });
  VisiblePairs vp;
  vp.rays.resize(total, 6);
  vp.rgb.resize(total, 3);
  Index at = 0;
  for (std::size_t g = 0; g < parts.size(); ++g) {
    const VisiblePairs& p = parts[g];
    const Index k = Index(p.vertex.size());
    vp.rays.middleRows(at, k) = p.rays;
    vp.rgb.middleRows(at, k) = p.rgb;
    for (Index v : p.vertex) vp.vertex.push_back(owned[g].empty() ? v : owned[g][std::size_t(v)]);
    for (std::int64_t c : p.candidate) vp.candidate.push_back(vp.candidates + c);  // numbered group after group
    vp.candidates += p.candidates;
    vp.rechecked += p.rechecked;
    at += k;
  }
  return vp;
}

ColourExtraction colour_extraction(const NeusModel& model, const Tensorf& V, const Tensorf& N, const CameraSet& cs,
                                   const ColourExtractionOptions& opt) {
  if (!any_mask(cs)) return colour_extraction(model, V, N, cs.cameras, opt);
  // Each group's per-vertex means, weighted by their view counts: the mean over all passing pairs.
  const Index nv = V.rows();
  Eigen::MatrixXd sum = Eigen::MatrixXd::Zero(nv, 3);
  ColourExtraction out;
  out.views.assign(std::size_t(nv), 0.f);
  ColourExtractionOptions inner = opt;
  inner.render.progress = nullptr;
  inner.recheck_progress = nullptr;
  for_each_group(cs, V, N, opt.render.progress, [&](const Tensorf& Vg, const Tensorf& Ng, const std::vector<Camera>& cams, const std::vector<Index>* map) {
    const ColourExtraction ce = colour_extraction(model, Vg, Ng, cams, inner);
    out.pairs += ce.pairs;
    out.rechecked += ce.rechecked;
    for (Index j = 0; j < Vg.rows(); ++j) {
      const float w = ce.views[std::size_t(j)];
      if (w == 0) continue;
      const Index v = map ? (*map)[std::size_t(j)] : j;
      sum.row(v) += double(w) * ce.C.row(j).head<3>().cast<double>();
      out.views[std::size_t(v)] += w;
    }
  });
  out.C.resize(nv, 4);
  for (Index v = 0; v < nv; ++v) {
    const float w = out.views[std::size_t(v)];
    if (w > 0)
      out.C.row(v).head<3>() = (sum.row(v) / double(w)).cast<float>();
    else
      out.C.row(v).head<3>().setConstant(opt.fallback);
    out.C(v, 3) = 1.f;
  }
  return out;
}

}  // namespace mneu
