#include <mneu/optim/geometry_editor.hpp>

#include <cmath>
#include <cstdio>
#include <optional>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/random.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/chamfer.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/mesh/sample.hpp>
#include <mneu/octree/octree_tets.hpp>
#include <mneu/optim/adam.hpp>
#include <mneu/optim/metrics.hpp>
#include <mneu/optim/node_cache.hpp>
#include <mneu/optim/preserve_term.hpp>
#include <mneu/optim/train_only.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

constexpr int kDivergenceSteps = 5;

void check_finite(float v, const char* what, long it) {
  if (!std::isfinite(v))
    throw Error(std::string("geometry edit: the ") + what + " loss became " + (std::isnan(v) ? "NaN" : "Inf") +
                " at iteration " + std::to_string(it) + "; nothing is written");
}

void check_inputs(const Mesh& source, const Mesh& target, const GeometryEditOptions& opt) {
  if (source.V.rows() > 0) validate_mesh(source, "source mesh");
  validate_mesh(target, "target mesh");
  if (opt.depths.empty()) throw Error("geometry edit: no octree depths");
  const float half = opt.root_size / 2;
  for (Index i = 0; i < target.V.rows(); ++i)
    if ((target.V.row(i).array().abs() > half).any())
      throw Error("target mesh", "vertex " + std::to_string(i),
                  "lies outside the editable box [-" + std::to_string(half) + ", " + std::to_string(half) + "]^3 (NeuS space)");
}

// The step's random draws (Eikonal points, then the preservation term's): one stream per iteration.
constexpr std::uint64_t kStepStage = random_stage("geometry edit step");

}  // namespace

EditGrid edit_grid(const Mesh& source, const Mesh& target, int depth, const GeometryEditOptions& opt) {
  OctreeOptions oo;
  oo.max_depth = depth;
  oo.min_points = opt.octree_k;
  oo.band = opt.band;
  std::vector<const Tensorf*> sets{&target.V};
  if (source.V.rows() > 0) sets.insert(sets.begin(), &source.V);
  const Octree tree = Octree::build(sets, oo, Eigen::Vector3d::Constant(-opt.root_size / 2), double(opt.root_size));
  EditGrid g;
  g.tm = octree_tets(tree, &g.stats);
  g.depth = depth;
  g.cell = opt.root_size / float(1 << depth);
  return g;
}

struct GeometryEditor::Impl {
  NeusModel& model;
  Mesh source, target;
  GeometryEditOptions opt;
  Tensorf samples;
  KdTree<float> tree;
  ad::Var<float> Q;
  std::vector<ad::Var<float>> params;
  TrainOnly only;
  Adam adam;
  PreservationTerm preserve;
  EditGrid finest, current;
  std::optional<NodeCache> cache;
  GeometryEditReport rep;
  long it = 0;
  int k = 0;  // step within the current depth
  float first_chamfer = 0;
  int over = 0;

  Impl(NeusModel& m, const Mesh& s, const Mesh& t, const GeometryEditOptions& o)
      : model(m), source(s), target(t), opt(o),
        samples(o.target_samples > 0 ? sample_surface(t, o.target_samples, o.seed + 1) : t.V),
        tree(samples, "target samples"), Q(ad::constant(samples)), params(m.group("sdf.")), only(m, NeusModel::kSdf),
        adam(params, AdamOptions{.lr = o.lr}), preserve(m, s, t, o) {}

  // Chamfer_mean(V, samples) and dChamfer/dV of the extracted vertices.
  void chamfer_term(GeometryStep& st) {
    const ad::Var<float> V = ad::param(Tensorf(st.mesh.V), "vertices");
    const ad::Var<float> L = chamfer(V, Q, tree, ChamferReduction::Mean);
    st.chamfer = L.item();
    check_finite(st.chamfer, "Chamfer", it);
    st.dV = ad::grad(std::vector<ad::Var<float>>{L}, std::vector<ad::Var<float>>{V})[0].value();
  }

  // A rise of the Chamfer loss far above its first value that lasts kDivergenceSteps steps (Adam's first
  // steps may jump and recover) is a divergence: an edit lowers it (seen with a step too large for the
  // network, e.g. lr 1e-3 on a reference-width network near its initialisation).
  void check_divergence(float chamfer) {
    if (it == 0) first_chamfer = chamfer;
    over = opt.divergence_factor > 0 && chamfer > opt.divergence_factor * first_chamfer ? over + 1 : 0;
    if (over < kDivergenceSteps) return;
    char m[320];
    std::snprintf(m, sizeof m,
                  "geometry edit: diverging: the Chamfer loss rose from %.3g to %.3g and stayed above %g x its first value "
                  "for %d steps (iteration %ld; a learning rate too large for this network? try a smaller --lr, e.g. "
                  "1e-4); nothing is written",
                  double(first_chamfer), double(chamfer), double(opt.divergence_factor), kDivergenceSteps, it);
    throw Error(m);
  }

  // Eikonal at a fixed-size, per-step subset of the target samples, and the preservation term; both
  // drawn from the step's stream, in that order. Returns their weighted sum.
  ad::Var<float> regularisers(GeometryStep& st) {
    using namespace ad;
    Random rng(opt.seed, kStepStage, std::uint64_t(it));
    Tensorf P(opt.eikonal_points, 3);
    for (int i = 0; i < opt.eikonal_points; ++i) P.row(i) = samples.row(Index(rng.below(std::uint64_t(samples.rows()))));
    const SdfOutput so = model.sdf_forward(constant(P), true);
    const Var<float> eik = eikonal_loss(so.gradient);
    st.eikonal = eik.item();
    check_finite(st.eikonal, "Eikonal", it);
    Var<float> total = scale(eik, opt.eikonal_weight);
    if (preserve.enabled()) {
      const Var<float> lp = preserve.loss(model, rng);
      st.preserve = lp.item();
      check_finite(st.preserve, "preservation", it);
      total = add(total, scale(lp, opt.preserve_weight));
    }
    return total;
  }
};

GeometryEditor::GeometryEditor(NeusModel& model, const Mesh& source, const Mesh& target, const GeometryEditOptions& opt) {
  check_inputs(source, target, opt);
  impl_ = std::make_unique<Impl>(model, source, target, opt);
  impl_->rep.preserve_anchors = impl_->preserve.anchors();
  impl_->finest = edit_grid(impl_->source, target, opt.depths.back(), opt);
}

GeometryEditor::~GeometryEditor() = default;

void GeometryEditor::set_depth(int depth) {
  Impl& s = *impl_;
  s.current = depth == s.finest.depth ? s.finest : edit_grid(s.source, s.target, depth, s.opt);
  s.rep.nodes_per_depth.push_back(s.current.stats.nodes);
  const float band = s.opt.active_band * s.current.cell;
  if (s.cache) s.rep.missed_sign_changes += s.cache->missed_sign_changes();
  s.cache.emplace(s.current.tm.nodes, band, s.opt.refresh_every > 1 ? &s.tree : nullptr);
  s.k = 0;
}

GeometryStep GeometryEditor::step(bool update) {
  Impl& s = *impl_;
  if (!s.cache) throw Error("geometry edit: step() before set_depth()");
  GeometryStep st;
  st.depth = s.current.depth;
  st.iter = s.it;
  st.full_pass = s.opt.refresh_every <= 1 || s.k % s.opt.refresh_every == 0;
  st.nodes = s.current.stats.nodes;
  st.evaluated = s.cache->update(s.model, st.full_pass);
  st.mesh = marching_tets(s.current.tm, s.cache->values().data(), 0.f);
  if (st.mesh.V.rows() == 0) {
    if (s.it == 0) throw Error("geometry edit: the field has no surface inside the octree (depth " + std::to_string(st.depth) + ")");
    throw Error("geometry edit: diverging: the field lost its surface at iteration " + std::to_string(s.it) +
                " (a learning rate too large for this network? try a smaller --lr, e.g. 1e-4); nothing is written");
  }
  s.adam.zero_grad();
  s.chamfer_term(st);
  if (update) s.check_divergence(st.chamfer);
  const SparseNodeGrad ng = marching_tets_backward(s.current.tm, s.cache->values().data(), 0.f, st.mesh, st.dV);
  s.cache->mark_crossing(ng);
  const Tensorf& nodes = s.current.tm.nodes;
  backprop_nodes(s.model, ng, [&](std::int64_t i) { return Eigen::Vector3f(nodes.row(i).transpose()); });
  ad::backward(s.regularisers(st));
  st.loss = st.chamfer + s.opt.eikonal_weight * st.eikonal + s.opt.preserve_weight * st.preserve;
  for (const auto& p : s.params)
    st.grads.push_back(p.grad().defined() ? p.grad().value() : Tensorf(Tensorf::Zero(p.rows(), p.cols())));
  if (!update) return st;
  s.adam.step();
  s.rep.nodes_evaluated += st.evaluated;
  s.rep.nodes_stepped += st.nodes;
  ++s.k;
  ++s.it;
  return st;
}

std::pair<double, double> GeometryEditor::measure() const {
  const Impl& s = *impl_;
  const auto values = evaluate_nodes(s.model, s.finest.tm.nodes);
  const auto r = marching_tets(s.finest.tm, values.data(), 0.f);
  if (r.V.rows() == 0 || r.F.rows() == 0) return {INFINITY, INFINITY};
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  ad::NoGrad off;
  const double vc = chamfer(ad::constant(Tensorf(r.V)), s.Q, s.tree, ChamferReduction::Mean).item();
  return {surface_chamfer(m, s.target, 100000, s.opt.seed + 11).total(), vc};
}

GeometryEditReport GeometryEditor::report() const {
  GeometryEditReport r = impl_->rep;
  if (impl_->cache) r.missed_sign_changes += impl_->cache->missed_sign_changes();  // the current depth's so far
  return r;
}

const EditGrid& GeometryEditor::grid() const { return impl_->current; }
const std::vector<ad::Var<float>>& GeometryEditor::params() const { return impl_->params; }

void GeometryEditor::check_parameters() const {
  for (const auto& p : impl_->params)
    if (!p.value().allFinite()) throw Error("geometry edit: the SDF network's parameters became NaN or Inf; nothing is written");
}

}  // namespace mneu::optim
