#include <mneu/optim/colour_editor.hpp>

#include <algorithm>
#include <cmath>
#include <optional>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/random.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/field/frozen_density.hpp>
#include <mneu/optim/adam.hpp>
#include <mneu/optim/train_only.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

constexpr std::uint64_t kCameraStage = random_stage("augmentation cameras");
constexpr std::uint64_t kBatchStage = random_stage("colour batch");

struct Errors {
  double painted = 0, unpainted = 0, painted_pair = 0, added = 0;
  std::int64_t painted_seen = 0, added_seen = 0;
};

// Errors of pair colours `rgb` against the target: per pair and per vertex (mean over its pairs), over
// the painted (flag 1 or 2), unpainted (0) and added (2) vertices.
Errors errors(const Tensorf& rgb, const std::vector<Index>& vertex, const Mesh& target,
              const std::vector<std::uint8_t>& painted) {
  const Index nv = target.V.rows();
  Tensorf sum = Tensorf::Zero(nv, 3);
  std::vector<double> n(std::size_t(nv), 0);
  double sp = 0, np = 0;
  for (std::size_t k = 0; k < vertex.size(); ++k) {
    const Index i = vertex[k];
    sum.row(i) += rgb.row(Index(k));
    n[std::size_t(i)] += 1;
    if (painted[std::size_t(i)]) sp += (rgb.row(Index(k)) - target.C.row(i).head<3>()).cwiseAbs().mean(), np += 1;
  }
  Errors e;
  e.painted_pair = np > 0 ? sp / np : 0;
  double sum_err[3] = {0, 0, 0}, count[3] = {0, 0, 0};  // unpainted, painted, added
  for (Index i = 0; i < nv; ++i) {
    if (n[std::size_t(i)] == 0) continue;
    const double err = (sum.row(i) / float(n[std::size_t(i)]) - target.C.row(i).head<3>()).cwiseAbs().mean();
    const int f = painted[std::size_t(i)];
    sum_err[f != 0] += err, count[f != 0] += 1;
    if (f == 2) sum_err[2] += err, count[2] += 1;
  }
  e.unpainted = count[0] > 0 ? sum_err[0] / count[0] : 0;
  e.painted = count[1] > 0 ? sum_err[1] / count[1] : 0;
  e.added = count[2] > 0 ? sum_err[2] / count[2] : 0;
  e.painted_seen = std::int64_t(count[1]);
  e.added_seen = std::int64_t(count[2]);
  return e;
}

void check_inputs(const Mesh& target, const std::vector<std::uint8_t>& painted, const ColourEditOptions& opt) {
  validate_mesh(target, "target mesh");
  if (!target.has_colors()) throw Error("target mesh", "", "has no vertex colours: a colour edit needs a painted mesh");
  if (painted.size() != std::size_t(target.V.rows())) throw Error("colour edit: one painted flag per vertex expected");
  if (opt.batch < 1 || opt.iters < 0 || !(opt.edited_fraction >= 0 && opt.edited_fraction <= 1))
    throw Error("colour edit: batch >= 1, iters >= 0 and edited_fraction in [0, 1] expected");
  if (opt.max_pairs < 1) throw Error("colour edit: max_pairs must be >= 1");
}

// The given cameras plus the augmentation: random cameras outside the object, facing the centre of the
// painted vertices.
std::vector<Camera> edit_cameras(const Mesh& target, const std::vector<std::uint8_t>& painted,
                                 const std::vector<Camera>& cameras, const ColourEditOptions& opt) {
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double n = 0;
  for (Index i = 0; i < target.V.rows(); ++i)
    if (painted[std::size_t(i)]) centre += target.V.row(i).transpose().cast<double>(), n += 1;
  std::vector<Camera> cams = cameras;
  if (n > 0) {
    const int w = cams.empty() ? 256 : cams[0].width, h = cams.empty() ? 256 : cams[0].height;
    const auto aug = augmentation_cameras(centre / n, opt.aug_cameras, opt.aug_radius, opt.aug_min_distance, w, h, opt.seed);
    cams.insert(cams.end(), aug.begin(), aug.end());
  }
  if (cams.empty()) throw Error("colour edit: no cameras");
  return cams;
}

// The supervising pairs: every visible pair, or an evenly strided subset of at most `cap`, painted pairs
// first (up to half of it). Sorted.
std::vector<Index> select_pairs(const std::vector<Index>& vertex, const std::vector<std::uint8_t>& painted,
                                std::size_t cap) {
  std::vector<Index> sel, pe, po;
  for (std::size_t k = 0; k < vertex.size(); ++k) (painted[std::size_t(vertex[k])] ? pe : po).push_back(Index(k));
  auto take = [&](const std::vector<Index>& from, std::size_t m) {
    if (m >= from.size()) {
      sel.insert(sel.end(), from.begin(), from.end());
      return;
    }
    for (std::size_t j = 0; j < m; ++j) sel.push_back(from[j * from.size() / m]);
  };
  const std::size_t ne = std::min(pe.size(), std::max(cap / 2, cap > po.size() ? cap - po.size() : std::size_t(0)));
  take(pe, ne);
  take(po, std::min(po.size(), cap - std::min(cap, ne)));
  std::sort(sel.begin(), sel.end());
  return sel;
}

}  // namespace

const char* to_string(ColourLoss l) { return l == ColourLoss::Pair ? "pair" : "vertex"; }

ColourLoss colour_loss(const std::string& name) {
  if (name == "pair") return ColourLoss::Pair;
  if (name == "vertex") return ColourLoss::Vertex;
  throw Error("colour loss", name, "unknown (expected pair or vertex)");
}

std::vector<Camera> augmentation_cameras(const Eigen::Vector3d& centre, int n, double radius, double min_distance,
                                         int width, int height, std::uint64_t seed) {
  std::vector<Camera> cams;
  for (int k = 0; k < n; ++k) {
    Random rng(seed, kCameraStage, 0, std::uint64_t(k));
    const double u = rng.uniform(), v = rng.uniform();
    const double z = 2 * u - 1, phi = 2 * M_PI * v, r = std::sqrt(std::max(0.0, 1 - z * z));
    const Eigen::Vector3d dir(r * std::cos(phi), r * std::sin(phi), z);
    Eigen::Vector3d eye = centre + radius * dir;
    // Outside the bounding sphere of the object: slide along the ray from the centre if needed.
    for (int t = 0; t < 64 && eye.norm() < min_distance; ++t) eye += 0.25 * dir;
    const Eigen::Vector3d up = std::abs(dir.z()) > 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitZ();
    cams.push_back(look_at(eye, centre, up, width, height, 0.9));
  }
  return cams;
}

struct ColourEditor::Impl {
  NeusModel& model;
  Mesh target;
  std::vector<std::uint8_t> painted;
  ColourEditOptions opt;
  RenderOptions ro;
  VisiblePairs vp;
  std::vector<Index> sel_vertex;   // target vertex of each supervising pair
  std::vector<Index> edited, other;  // supervising pairs of painted / other vertices
  FrozenRays fr;
  Tensorf target_rgb;              // per supervising pair
  // The vertex loss: the supervising pairs of each target vertex (CSR), the vertices with some (painted
  // ones apart) and the target colour of each vertex.
  std::vector<Index> first, pairs_by_vertex, seen_vertices, painted_vertices;
  Tensorf vertex_rgb;
  ColourEditReport rep;
  std::vector<ad::Var<float>> params;
  std::optional<TrainOnly> only;
  std::optional<Adam> adam;
  int it = 0;

  Impl(NeusModel& m, const Mesh& t, const std::vector<std::uint8_t>& p, const ColourEditOptions& o)
      : model(m), target(t), painted(p), opt(o), ro(o.render) {
    ro.perturb = false;
  }

  // Visible pairs, the supervising subset, its frozen-density cache and the errors before.
  void build(const std::vector<Camera>& cams) {
    ColourExtractionOptions co;
    co.eps = opt.eps;
    co.render = ro;
    const double t0 = now_seconds();
    vp = visible_pairs(model, target.V, vertex_normals(target), cams, co);
    if (vp.vertex.empty()) throw Error("colour edit: no camera sees any vertex of the target mesh");
    const std::vector<Index> sel = select_pairs(vp.vertex, painted, std::size_t(opt.max_pairs));
    Tensorf sel_rays(Index(sel.size()), 6);
    sel_vertex.resize(sel.size());
    for (std::size_t j = 0; j < sel.size(); ++j) {
      sel_rays.row(Index(j)) = vp.rays.row(sel[j]);
      sel_vertex[j] = vp.vertex[std::size_t(sel[j])];
    }
    for (std::size_t k = 0; k < sel.size(); ++k) (painted[std::size_t(sel_vertex[k])] ? edited : other).push_back(Index(k));
    fr = freeze_rays(model, sel_rays, ro, opt.min_weight, opt.cache_budget);
    rep.seconds_cache = now_seconds() - t0;
    rep.pairs = std::int64_t(vp.vertex.size());
    rep.supervised_pairs = std::int64_t(sel.size());
    rep.painted_pairs = std::int64_t(edited.size());
    rep.cameras = std::int64_t(cams.size());
    rep.cached_samples = fr.kept();
    rep.total_samples = fr.total_samples;
    rep.max_dropped = fr.dropped.rows() ? fr.dropped.maxCoeff() : 0.f;
    const Errors before = errors(vp.rgb, vp.vertex, target, painted);
    rep.painted_error_before = before.painted;
    rep.unpainted_error_before = before.unpainted;
    rep.painted_pair_error_before = before.painted_pair;
    rep.new_geometry_error_before = before.added;
    rep.painted_vertices_seen = before.painted_seen;
    rep.new_geometry_vertices_seen = before.added_seen;
  }

  // The supervising pairs grouped by vertex, for the vertex loss.
  void group_by_vertex() {
    const Index nv = target.V.rows();
    first.assign(std::size_t(nv) + 1, 0);
    for (const Index v : sel_vertex) ++first[std::size_t(v) + 1];
    for (Index v = 0; v < nv; ++v) first[std::size_t(v) + 1] += first[std::size_t(v)];
    pairs_by_vertex.resize(sel_vertex.size());
    std::vector<Index> fill(first.begin(), first.end() - 1);
    for (std::size_t k = 0; k < sel_vertex.size(); ++k) pairs_by_vertex[std::size_t(fill[std::size_t(sel_vertex[k])]++)] = Index(k);
    for (Index v = 0; v < nv; ++v)
      if (first[std::size_t(v) + 1] > first[std::size_t(v)]) {
        seen_vertices.push_back(v);
        if (painted[std::size_t(v)]) painted_vertices.push_back(v);
      }
  }

  // The target colour of each supervising pair: the painted vertex colour; on the others the vertex
  // colour or (keep_unpainted_renders) what the source model renders for that very pair. Supervising
  // them with the view-averaged vertex colour would flatten every view's shading, away from the paint as
  // much as near it.
  void set_targets() {
    target_rgb.resize(Index(sel_vertex.size()), 3);
    for (std::size_t k = 0; k < sel_vertex.size(); ++k) target_rgb.row(Index(k)) = target.C.row(sel_vertex[k]).head<3>();
    if (opt.keep_unpainted_renders && !other.empty()) {
      const Tensorf own = frozen_colour_infer(model, fr);
      for (const Index k : other) target_rgb.row(k) = own.row(k);
    }
    // Per vertex: the mean of its pairs' targets (the vertex colour, or the mean of the model's renders).
    vertex_rgb = Tensorf::Zero(target.V.rows(), 3);
    for (const Index v : seen_vertices) {
      for (Index j = first[std::size_t(v)]; j < first[std::size_t(v) + 1]; ++j)
        vertex_rgb.row(v) += target_rgb.row(pairs_by_vertex[std::size_t(j)]);
      vertex_rgb.row(v) /= float(first[std::size_t(v) + 1] - first[std::size_t(v)]);
    }
  }

  // The pairs of iteration it: the first n_edit draws from the painted pairs, the rest from all pairs (so
  // painted pairs make up at least edited_fraction of the batch, more where they are common).
  // The vertex loss's batch of iteration it: vertices and all their supervising pairs, the first
  // edited_fraction of the pairs from painted vertices, up to `batch` pairs. slot: each pair's vertex
  // draw; tc: each draw's target; inv: 1 / its pair count.
  std::vector<Index> draw_vertices(std::vector<Index>& slot, Tensorf& tc, Tensorf& inv) const {
    Random rng(opt.seed, kBatchStage, std::uint64_t(it));
    const std::size_t n_edit = painted_vertices.empty() ? 0 : std::size_t(std::ceil(opt.edited_fraction * float(opt.batch)));
    std::vector<Index> ids, drawn;
    slot.clear();
    while (ids.size() < std::size_t(opt.batch)) {
      const bool from_painted = !painted_vertices.empty() && (ids.size() < n_edit || painted_vertices.size() == seen_vertices.size());
      const auto& from = from_painted ? painted_vertices : seen_vertices;
      const Index v = from[std::size_t(rng.below(from.size()))];
      for (Index j = first[std::size_t(v)]; j < first[std::size_t(v) + 1]; ++j) {
        ids.push_back(pairs_by_vertex[std::size_t(j)]);
        slot.push_back(Index(drawn.size()));
      }
      drawn.push_back(v);
    }
    tc.resize(Index(drawn.size()), 3);
    inv.resize(Index(drawn.size()), 3);
    for (std::size_t d = 0; d < drawn.size(); ++d) {
      tc.row(Index(d)) = vertex_rgb.row(drawn[d]);
      inv.row(Index(d)).setConstant(1.f / float(first[std::size_t(drawn[d]) + 1] - first[std::size_t(drawn[d])]));
    }
    return ids;
  }

  std::vector<Index> draw(Tensorf& tc) const {
    const int n_edit = edited.empty() ? 0 : std::max(int(std::ceil(opt.edited_fraction * float(opt.batch))), 1);
    std::vector<Index> ids(std::size_t(opt.batch));
    tc.resize(opt.batch, 3);
    Random rng(opt.seed, kBatchStage, std::uint64_t(it));
    for (int b = 0; b < opt.batch; ++b) {
      const bool from_edited = (b < n_edit || other.empty()) && !edited.empty();
      const Index k = from_edited ? edited[std::size_t(rng.below(edited.size()))] : Index(rng.below(sel_vertex.size()));
      ids[std::size_t(b)] = k;
      tc.row(b) = target_rgb.row(k);
    }
    return ids;
  }
};

ColourEditor::ColourEditor(NeusModel& model, const Mesh& target, const std::vector<std::uint8_t>& painted,
                           const std::vector<Camera>& cameras, const ColourEditOptions& opt) {
  check_inputs(target, painted, opt);
  impl_ = std::make_unique<Impl>(model, target, painted, opt);
  impl_->build(edit_cameras(target, painted, cameras, opt));
  impl_->group_by_vertex();
  impl_->set_targets();
  impl_->params = model.group(NeusModel::kColor);
  impl_->only.emplace(model, NeusModel::kColor);
  impl_->adam.emplace(impl_->params, AdamOptions{.lr = opt.lr});
}

ColourEditor::~ColourEditor() = default;

ColourStep ColourEditor::step(bool update) {
  using namespace ad;
  Impl& s = *impl_;
  ColourStep st;
  st.iter = s.it;
  Tensorf tc, inv;
  std::vector<Index> slot;
  const bool per_vertex = s.opt.loss == ColourLoss::Vertex;
  st.batch = per_vertex ? s.draw_vertices(slot, tc, inv) : s.draw(tc);
  s.adam->zero_grad();
  // The loss on a detached copy of the rendered colours gives dL/drgb; backward from the render with
  // that seed gives the parameters' gradients (the chain rule split in two, as the geometry step does).
  const Var<float> rgb = frozen_colour(s.model, s.fr, st.batch);
  const Var<float> R = param(Tensorf(rgb.value()), "colours");
  // Per vertex: the mean of its pairs' colours (scatter the pairs onto their draws, times 1 / count).
  const Var<float> C = per_vertex ? mul(scatter_add_rows(R, slot, tc.rows()), constant(inv)) : R;
  const Var<float> loss = scale(mean(square(sub(C, constant(tc)))), s.opt.loss_weight);
  st.loss = loss.item();
  if (!std::isfinite(st.loss))
    throw Error("colour edit: the loss became " + std::string(std::isnan(st.loss) ? "NaN" : "Inf") + " at iteration " +
                std::to_string(s.it) + "; nothing is written");
  const Var<float> dR = grad(std::vector<Var<float>>{loss}, std::vector<Var<float>>{R})[0];
  st.d_rgb = dR.value();
  backward(rgb, dR);
  for (const auto& p : params())
    st.grads.push_back(p.grad().defined() ? p.grad().value() : Tensorf(Tensorf::Zero(p.rows(), p.cols())));
  if (!update) return st;
  s.adam->step();
  ++s.it;
  return st;
}

Index ColourEditor::pair_vertex(Index k) const { return impl_->sel_vertex[std::size_t(k)]; }
const std::vector<ad::Var<float>>& ColourEditor::params() const { return impl_->params; }
const ColourEditReport& ColourEditor::report() const { return impl_->rep; }

ColourEditReport ColourEditor::finish() {
  Impl& s = *impl_;
  for (const auto& p : s.params)
    if (!p.value().allFinite()) throw Error("colour edit: the colour network's parameters became NaN or Inf; nothing is written");
  // After: the same pairs rendered again with the full renderer.
  const Errors after = errors(render_rays(s.model, s.vp.rays, s.ro).rgb, s.vp.vertex, s.target, s.painted);
  s.rep.painted_error_after = after.painted;
  s.rep.unpainted_error_after = after.unpainted;
  s.rep.painted_pair_error_after = after.painted_pair;
  s.rep.new_geometry_error_after = after.added;
  return s.rep;
}

}  // namespace mneu::optim
