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
#include <mneu/optim/step_control.hpp>
#include <mneu/optim/train_only.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

std::string fmt(const char* f, double a, double b = 0) {
  char m[200];
  std::snprintf(m, sizeof m, f, a, b);
  return m;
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
// The nodes a step's backward runs on, with backprop_nodes (its own stream: the other draws unchanged).
constexpr std::uint64_t kNodeStage = random_stage("geometry edit backprop nodes");

}  // namespace

EditGridOptions grid_options(const GeometryEditOptions& opt) {
  EditGridOptions go = opt.grid;
  go.octree_k = opt.octree_k;
  go.band = opt.band;
  go.root_size = opt.root_size;
  go.seed = opt.seed;
  return go;
}

EditGrid edit_grid(const Mesh& source, const Mesh& target, int depth, const GeometryEditOptions& opt) {
  return edit_grid(source, target, depth, grid_options(opt));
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
  StepControl control;
  PreservationTerm preserve;
  EditGrid finest, current;
  std::optional<NodeCache> cache;
  GeometryEditReport rep;
  std::int64_t missed_done = 0, full_done = 0;  // of the depths before the current one
  long it = 0;
  int k = 0;  // step within the current depth

  Impl(NeusModel& m, const Mesh& s, const Mesh& t, const GeometryEditOptions& o)
      : model(m), source(s), target(t), opt(o),
        samples(o.target_samples > 0 ? sample_surface(t, o.target_samples, o.seed + 1) : t.V),
        tree(samples, "target samples"), Q(ad::constant(samples)), params(m.group("sdf.")), only(m, NeusModel::kSdf),
        adam(params, AdamOptions{.lr = o.lr}),
        control(params, adam, o.lr,
                StepControlOptions{o.step_back_factor, o.step_back_patience, o.healthy_factor, o.lr_factor, o.max_step_backs}),
        preserve(m, s, t, o) {}

  // Chamfer_mean(V, samples) and dChamfer/dV of the extracted vertices.
  void chamfer_term(GeometryStep& st) {
    const ad::Var<float> V = ad::param(Tensorf(st.mesh.V), "vertices");
    const ad::Var<float> L = chamfer(V, Q, tree, ChamferReduction::Mean);
    st.chamfer = L.item();
    if (std::isfinite(st.chamfer)) st.dV = ad::grad(std::vector<ad::Var<float>>{L}, std::vector<ad::Var<float>>{V})[0].value();
  }

  // Eikonal at a fixed-size, per-step subset of the target samples, and the preservation term; both
  // drawn from the step's stream, in that order. Returns their weighted sum.
  ad::Var<float> regularisers(GeometryStep& st) {
    using namespace ad;
    Random rng(opt.seed, kStepStage, std::uint64_t(it));
    Tensorf P(opt.eikonal_points, 3);
    for (int i = 0; i < opt.eikonal_points; ++i) P.row(i) = samples.row(Index(rng.below(std::uint64_t(samples.rows()))));
    const SdfOutput so = model.sdf_forward(constant(P), true, false);
    const Var<float> eik = eikonal_loss(so.gradient);
    st.eikonal = eik.item();
    Var<float> total = scale(eik, opt.eikonal_weight);
    if (preserve.enabled()) {
      const Var<float> lp = preserve.loss(model, rng);
      st.preserve = lp.item();
      total = add(total, scale(lp, opt.preserve_weight));
    }
    return total;
  }

  // A failed step: without update an Error; else back to the last healthy state (step control). A
  // partial pass's stale values are audited first: did its mesh miss a surface?
  GeometryStep& fail(GeometryStep& st, bool update, const std::string& why) {
    if (!update) throw Error("geometry edit: " + why + " at iteration " + std::to_string(it));
    if (!st.full_pass) cache->audit(model);
    const double lr_before = control.lr();
    const long from = it;
    const long to = control.step_back("geometry edit: " + why + " at iteration " + std::to_string(it));
    k -= int(it - to);
    it = to;
    cache->invalidate();
    rep.step_backs.push_back({st.depth, from, to, why, lr_before, control.lr()});
    st.event = "step control: " + why + " at iteration " + std::to_string(from) + "; back to iteration " +
               std::to_string(to) + fmt(" with the learning rate %.3g (was %.3g)", control.lr(), lr_before);
    return st;
  }

  std::string rise(float chamfer) const {
    return fmt("the Chamfer loss rose to %.3g (%.3g x its lowest of this depth)", chamfer, chamfer / control.lowest());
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
  if (s.cache) s.missed_done += s.cache->missed_sign_changes(), s.full_done += s.cache->full_passes();
  NodeCacheOptions co;
  co.band = s.opt.active_band * s.current.cell;
  co.refresh_every = s.opt.refresh_every;
  co.drift_fraction = s.opt.drift_fraction;
  co.probes = s.opt.probes;
  co.per_node = s.opt.node_schedule_per_node;
  co.floor = s.current.cell;
  co.rate_fraction = s.opt.node_rate_fraction;
  s.cache.emplace(s.current.tm.nodes, co, s.opt.refresh_every > 1 ? &s.tree : nullptr);
  s.control.restart(s.it);
  s.k = 0;
}

int GeometryEditor::depth_step() const { return impl_->k; }

GeometryStep GeometryEditor::step(bool update) {
  Impl& s = *impl_;
  if (!s.cache) throw Error("geometry edit: step() before set_depth()");
  GeometryStep st;
  st.depth = s.current.depth;
  st.iter = s.it;
  st.nodes = s.current.stats.nodes;
  if (update) s.control.begin(s.it);
  const NodePass pass = s.cache->update(s.model);
  st.full_pass = pass.full();
  st.evaluated = pass.evaluated;
  if (update) s.rep.nodes_evaluated += st.evaluated, s.rep.nodes_stepped += st.nodes, ++s.rep.steps;
  st.mesh = marching_tets(s.current.tm, s.cache->values().data(), 0.f);
  if (st.mesh.V.rows() == 0) {
    if (s.it == 0) throw Error("geometry edit: the field has no surface inside the octree (depth " + std::to_string(st.depth) + ")");
    return s.fail(st, update, "the field lost its surface");
  }
  s.adam.zero_grad();
  s.chamfer_term(st);
  if (!std::isfinite(st.chamfer)) return s.fail(st, update, "the Chamfer loss is not finite");
  if (update && s.control.diverging(st.chamfer)) return s.fail(st, update, s.rise(st.chamfer));
  const SparseNodeGrad ng = marching_tets_backward(s.current.tm, s.cache->values().data(), 0.f, st.mesh, st.dV);
  s.cache->mark_crossing(ng);
  const Tensorf& nodes = s.current.tm.nodes;
  Random node_rng(s.opt.seed, kNodeStage, std::uint64_t(s.it));
  const SparseNodeGrad used = s.opt.backprop_nodes > 0 ? sample_node_grad(ng, s.opt.backprop_nodes, node_rng) : ng;
  st.backprop_nodes = std::int64_t(used.node.size());
  if (update) s.rep.crossing_nodes += std::int64_t(ng.node.size()), s.rep.backprop_nodes += st.backprop_nodes;
  backprop_nodes(s.model, used, [&](std::int64_t i) { return Eigen::Vector3f(nodes.row(i).transpose()); });
  ad::backward(s.regularisers(st));
  st.loss = st.chamfer + s.opt.eikonal_weight * st.eikonal + s.opt.preserve_weight * st.preserve;
  if (!std::isfinite(st.loss)) return s.fail(st, update, "the Eikonal or preservation loss is not finite");
  for (const auto& p : s.params)
    st.grads.push_back(p.grad().defined() ? p.grad().value() : Tensorf(Tensorf::Zero(p.rows(), p.cols())));
  if (!update) return st;
  s.adam.step();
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
  const Impl& s = *impl_;
  GeometryEditReport r = s.rep;
  r.missed_sign_changes = s.missed_done + (s.cache ? s.cache->missed_sign_changes() : 0);
  r.full_passes = s.full_done + (s.cache ? s.cache->full_passes() : 0);
  r.lr_final = s.control.lr();
  return r;
}

const EditGrid& GeometryEditor::grid() const { return impl_->current; }
const std::vector<ad::Var<float>>& GeometryEditor::params() const { return impl_->params; }

void GeometryEditor::check_parameters() const {
  for (const auto& p : impl_->params)
    if (!p.value().allFinite()) throw Error("geometry edit: the SDF network's parameters became NaN or Inf; nothing is written");
}

}  // namespace mneu::optim
