#include "optim/geometry_edit.hpp"

#include <cmath>

#include "autodiff/backward.hpp"
#include "autodiff/ops.hpp"
#include "core/error.hpp"
#include "mesh/chamfer.hpp"
#include "mesh/extract.hpp"
#include "mesh/kdtree.hpp"
#include "mesh/marching_tets.hpp"
#include "mesh/sample.hpp"
#include "octree/octree.hpp"
#include "octree/octree_tets.hpp"
#include "optim/adam.hpp"

namespace mneu::optim {

using Eigen::Index;

namespace {

struct Grid {
  TetMesh tm;
  std::int64_t nodes = 0;
};

Grid octree_grid(const Mesh& source, const Mesh& target, int depth, const GeometryEditOptions& opt) {
  OctreeOptions oo;
  oo.max_depth = depth;
  oo.min_points = opt.octree_k;
  oo.band = opt.band;
  const Octree tree = Octree::build({&source.V, &target.V}, oo, Eigen::Vector3d::Constant(-opt.root_size / 2),
                                    double(opt.root_size));
  Grid g;
  OctreeStats st;
  g.tm = octree_tets(tree, &st);
  g.nodes = st.nodes;
  return g;
}

// Restores requires_grad on every parameter when the edit ends, normally or by an exception.
struct TrainOnlySdf {
  NeusModel& m;
  explicit TrainOnlySdf(NeusModel& model) : m(model) {
    for (auto& p : m.params().all()) p.node->requires_grad = p.name().rfind(NeusModel::kSdf, 0) == 0;
  }
  ~TrainOnlySdf() {
    for (auto& p : m.params().all()) p.node->requires_grad = true;
  }
};

void check_finite(float v, const char* what, long it) {
  if (!std::isfinite(v))
    throw Error(std::string("geometry edit: the ") + what + " loss became " + (std::isnan(v) ? "NaN" : "Inf") +
                " at iteration " + std::to_string(it) + "; nothing is written");
}

double mean_chamfer(const NeusModel& model, const Grid& g, const Tensorf& samples, const KdTree<float>& tree) {
  const auto values = evaluate_nodes(model, g.tm.nodes);
  const auto r = marching_tets(g.tm, values.data(), 0.f);
  if (r.V.rows() == 0) return INFINITY;
  ad::NoGrad off;
  return chamfer(ad::constant(Tensorf(r.V)), ad::constant(samples), tree, ChamferReduction::Mean).item();
}

}  // namespace

GeometryEditReport geometry_edit(NeusModel& model, const Mesh& source, const Mesh& target,
                                 const GeometryEditOptions& opt,
                                 const std::function<void(const GeometryEditProgress&)>& progress) {
  using namespace ad;
  validate_mesh(source, "source mesh");
  validate_mesh(target, "target mesh");
  if (opt.depths.empty()) throw Error("geometry edit: no octree depths");
  const float half = opt.root_size / 2;
  for (Index i = 0; i < target.V.rows(); ++i)
    if ((target.V.row(i).array().abs() > half).any())
      throw Error("target mesh", "vertex " + std::to_string(i),
                  "lies outside the editable box [-" + std::to_string(half) + ", " + std::to_string(half) + "]^3 (NeuS space)");
  const Tensorf samples = sample_surface(target, opt.target_samples, opt.seed + 1);
  const KdTree<float> tree(samples, "target samples");
  const Var<float> Q = constant(samples);
  // Only the SDF network trains.
  std::vector<Var<float>> sdf_params = model.group("sdf.");
  TrainOnlySdf only(model);
  Adam adam(sdf_params, AdamOptions{.lr = opt.lr});
  GeometryEditReport rep;
  const Grid finest = octree_grid(source, target, opt.depths.back(), opt);
  rep.chamfer_before = mean_chamfer(model, finest, samples, tree);
  const long total = long(opt.depths.size()) * opt.iters_per_depth;
  long it = 0;
  for (int depth : opt.depths) {
    const Grid g = depth == opt.depths.back() ? finest : octree_grid(source, target, depth, opt);
    rep.nodes_per_depth.push_back(g.nodes);
    for (int k = 0; k < opt.iters_per_depth; ++k, ++it) {
      const auto values = evaluate_nodes(model, g.tm.nodes);
      const auto r = marching_tets(g.tm, values.data(), 0.f);
      if (r.V.rows() == 0) throw Error("geometry edit: the field has no surface inside the octree (depth " + std::to_string(depth) + ")");
      adam.zero_grad();
      const Var<float> V = param(Tensorf(r.V));
      const Var<float> L = chamfer(V, Q, tree, ChamferReduction::Mean);
      check_finite(L.item(), "Chamfer", it);
      const Tensorf dV = grad(std::vector<Var<float>>{L}, std::vector<Var<float>>{V})[0].value();
      const SparseNodeGrad ng = marching_tets_backward(g.tm, values.data(), 0.f, r, dV);
      backprop_nodes(model, ng, [&](std::int64_t i) { return Eigen::Vector3f(g.tm.nodes.row(i).transpose()); });
      // Eikonal term at a fixed-size, per-step subset of the target samples.
      Tensorf P(opt.eikonal_points, 3);
      std::uint64_t s = opt.seed * 0x9E3779B97F4A7C15ull + std::uint64_t(it) * 0xBF58476D1CE4E5B9ull + 1;
      for (int i = 0; i < opt.eikonal_points; ++i) {
        s ^= s >> 31;
        s *= 0x94D049BB133111EBull;
        s ^= s >> 29;
        P.row(i) = samples.row(Index(s % std::uint64_t(samples.rows())));
      }
      const SdfOutput so = model.sdf_forward(constant(P), true);
      const Var<float> eik = eikonal_loss(so.gradient);
      check_finite(eik.item(), "Eikonal", it);
      backward(scale(eik, opt.eikonal_weight));
      adam.step();
      if (progress) {
        GeometryEditProgress p;
        p.depth = depth;
        p.iter = it + 1;
        p.iters = total;
        p.chamfer = L.item();
        p.eikonal = eik.item();
        p.nodes = g.nodes;
        p.vertices = r.V.rows();
        progress(p);
      }
    }
  }
  for (const auto& p : sdf_params)
    if (!p.value().allFinite()) throw Error("geometry edit: the SDF network's parameters became NaN or Inf; nothing is written");
  rep.chamfer_after = mean_chamfer(model, finest, samples, tree);
  return rep;
}

}  // namespace mneu::optim
