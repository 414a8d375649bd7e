#include <mneu/optim/geometry_edit.hpp>

#include <cmath>
#include <cstdio>
#include <optional>
#include <tuple>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/mesh/chamfer.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/sample.hpp>
#include <mneu/octree/octree.hpp>
#include <mneu/octree/octree_tets.hpp>
#include <mneu/optim/adam.hpp>
#include <mneu/optim/metrics.hpp>
#include <mneu/optim/train_only.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

constexpr int kDivergenceSteps = 5;

struct Grid {
  TetMesh tm;
  std::int64_t nodes = 0;
};

Grid octree_grid(const Mesh& source, const Mesh& target, int depth, const GeometryEditOptions& opt) {
  EditGridOptions go = opt.grid;
  go.octree_k = opt.octree_k;
  go.band = opt.band;
  go.root_size = opt.root_size;
  go.seed = opt.seed;
  EditGrid eg = edit_grid(source, target, depth, go);
  Grid g;
  g.tm = std::move(eg.tm);
  g.nodes = eg.stats.nodes;
  return g;
}

void check_finite(float v, const char* what, long it) {
  if (!std::isfinite(v))
    throw Error(std::string("geometry edit: the ") + what + " loss became " + (std::isnan(v) ? "NaN" : "Inf") +
                " at iteration " + std::to_string(it) + "; nothing is written");
}

// (surface Chamfer to the target, vertex Chamfer to its samples) of the field's mesh on grid g.
std::pair<double, double> measure(const NeusModel& model, const Grid& g, const Mesh& target, const Tensorf& samples,
                                  const KdTree<float>& tree, std::uint64_t seed) {
  const auto values = evaluate_nodes(model, g.tm.nodes);
  const auto r = marching_tets(g.tm, values.data(), 0.f);
  if (r.V.rows() == 0 || r.F.rows() == 0) return {INFINITY, INFINITY};
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  ad::NoGrad off;
  const double vc = chamfer(ad::constant(Tensorf(r.V)), ad::constant(samples), tree, ChamferReduction::Mean).item();
  return {surface_chamfer(m, target, 100000, seed + 11).total(), vc};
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
  TrainOnly only(model, NeusModel::kSdf);
  Adam adam(sdf_params, AdamOptions{.lr = opt.lr});
  GeometryEditReport rep;
  // Preservation anchors: source vertices on the target surface (unchanged), with their normals.
  std::vector<Index> anchors;
  Tensorf source_normals;
  std::optional<NeusModel> original;
  if (opt.preserve_weight > 0 && opt.preserve_points > 0) {
    const double tol = 0.1 * mean_edge_length(source), tol2 = tol * tol;
    const auto cp = closest_surface_points(target, source.V);  // source vertex -> target surface
    const auto tp = closest_surface_points(source, target.V);  // target vertex -> source surface
    // The changed points: source vertices off the target surface, target vertices off the source surface.
    std::vector<Eigen::Vector3f> changed;
    for (Index i = 0; i < source.V.rows(); ++i)
      if (double(cp[std::size_t(i)].d2) > tol2) changed.push_back(source.V.row(i).transpose());
    for (Index i = 0; i < target.V.rows(); ++i)
      if (double(tp[std::size_t(i)].d2) > tol2) changed.push_back(target.V.row(i).transpose());
    std::vector<Index> near_idx;
    std::vector<float> near_d2(std::size_t(source.V.rows()), INFINITY);
    if (!changed.empty()) {
      Tensorf Cp(Index(changed.size()), 3);
      for (std::size_t i = 0; i < changed.size(); ++i) Cp.row(Index(i)) = changed[i].transpose();
      KdTree<float>(Cp, "changed points").nearest(source.V, near_idx, near_d2);
    }
    const float clear2 = opt.preserve_clearance * opt.preserve_clearance;
    for (Index i = 0; i < source.V.rows(); ++i)
      if (double(cp[std::size_t(i)].d2) <= tol2 && near_d2[std::size_t(i)] >= clear2) anchors.push_back(i);
    source_normals = vertex_normals(source);
    original.emplace(model.clone());
  }
  // Free space: the box around both meshes, grown by preserve_clearance; outside it the target has no
  // surface, so the field must not grow one there (a floater the coarse octree cells would not see).
  Eigen::AlignedBox3f box;
  for (const Mesh* m : {&source, &target})
    for (Index i = 0; i < m->V.rows(); ++i) box.extend(Eigen::Vector3f(m->V.row(i).transpose()));
  box.min().array() -= opt.preserve_clearance;
  box.max().array() += opt.preserve_clearance;
  rep.preserve_anchors = std::int64_t(anchors.size());
  const Grid finest = octree_grid(source, target, opt.depths.back(), opt);
  std::tie(rep.chamfer_before, rep.vertex_chamfer_before) = measure(model, finest, target, samples, tree, opt.seed);
  const long total = long(opt.depths.size()) * opt.iters_per_depth;
  long it = 0;
  float first_chamfer = 0;
  int over = 0;
  for (int depth : opt.depths) {
    const Grid g = depth == opt.depths.back() ? finest : octree_grid(source, target, depth, opt);
    rep.nodes_per_depth.push_back(g.nodes);
    const std::size_t n_nodes = std::size_t(g.tm.nodes.rows());
    // Incremental evaluation: between full passes only the active nodes are re-evaluated (see the
    // header); the others keep their last value.
    const float band_abs = opt.active_band * opt.root_size / float(1 << depth);
    std::vector<char> near_target(n_nodes, 0), crossing(n_nodes, 0), active(n_nodes, 1);
    if (opt.refresh_every > 1) {
      std::vector<Index> idx;
      std::vector<float> d2;
      tree.nearest(g.tm.nodes, idx, d2);
      for (std::size_t i = 0; i < n_nodes; ++i) near_target[i] = d2[i] < band_abs * band_abs;
    }
    std::vector<float> values;
    for (int k = 0; k < opt.iters_per_depth; ++k, ++it) {
      std::int64_t evaluated = 0;
      if (opt.refresh_every <= 1 || k % opt.refresh_every == 0) {
        std::vector<float> fresh = evaluate_nodes(model, g.tm.nodes);
        for (std::size_t i = 0; i < values.size(); ++i)
          if (!active[i] && ((fresh[i] < 0) != (values[i] < 0))) ++rep.missed_sign_changes;
        values = std::move(fresh);
        std::fill(active.begin(), active.end(), char(1));
        evaluated = std::int64_t(n_nodes);
      } else {
        std::vector<std::int64_t> list;
        for (std::size_t i = 0; i < n_nodes; ++i) {
          active[i] = near_target[i] || crossing[i] || std::abs(values[i]) < band_abs;
          if (active[i]) list.push_back(std::int64_t(i));
        }
        Tensorf P(Index(list.size()), 3);
        for (std::size_t j = 0; j < list.size(); ++j) P.row(Index(j)) = g.tm.nodes.row(list[j]);
        const std::vector<float> v = evaluate_nodes(model, P);
        for (std::size_t j = 0; j < list.size(); ++j) values[std::size_t(list[j])] = v[j];
        evaluated = std::int64_t(list.size());
      }
      rep.nodes_evaluated += evaluated;
      rep.nodes_stepped += std::int64_t(n_nodes);
      const auto r = marching_tets(g.tm, values.data(), 0.f);
      if (r.V.rows() == 0) {
        if (it == 0) throw Error("geometry edit: the field has no surface inside the octree (depth " + std::to_string(depth) + ")");
        throw Error("geometry edit: diverging: the field lost its surface at iteration " + std::to_string(it) +
                    " (a learning rate too large for this network? try a smaller --lr, e.g. 1e-4); nothing is written");
      }
      adam.zero_grad();
      const Var<float> V = param(Tensorf(r.V));
      const Var<float> L = chamfer(V, Q, tree, ChamferReduction::Mean);
      check_finite(L.item(), "Chamfer", it);
      // Blow-up: an edit lowers the Chamfer loss; one that rises far above its first value is diverging
      // (seen with a step too large for the network, e.g. lr 1e-3 on a reference-width network near
      // its initialisation), and would end with no surface or a wrong one.
      // Adam's first steps may jump and recover (a coarse depth shows it most), so only a rise that
      // lasts kDivergenceSteps steps counts.
      if (it == 0) first_chamfer = L.item();
      over = opt.divergence_factor > 0 && L.item() > opt.divergence_factor * first_chamfer ? over + 1 : 0;
      if (over >= kDivergenceSteps) {
        char m[320];
        std::snprintf(m, sizeof m,
                      "geometry edit: diverging: the Chamfer loss rose from %.3g to %.3g and stayed above %g x its first value "
                      "for %d steps (iteration %ld; a learning rate too large for this network? try a smaller --lr, e.g. "
                      "1e-4); nothing is written",
                      double(first_chamfer), double(L.item()), double(opt.divergence_factor), kDivergenceSteps, it);
        throw Error(m);
      }
      const Tensorf dV = grad(std::vector<Var<float>>{L}, std::vector<Var<float>>{V})[0].value();
      const SparseNodeGrad ng = marching_tets_backward(g.tm, values.data(), 0.f, r, dV);
      std::fill(crossing.begin(), crossing.end(), char(0));
      for (std::int64_t i : ng.node) crossing[std::size_t(i)] = 1;
      backprop_nodes(model, ng, [&](std::int64_t i) { return Eigen::Vector3f(g.tm.nodes.row(i).transpose()); });
      // Eikonal term at a fixed-size, per-step subset of the target samples.
      Tensorf P(opt.eikonal_points, 3);
      std::uint64_t s = opt.seed * 0x9E3779B97F4A7C15ull + std::uint64_t(it) * 0xBF58476D1CE4E5B9ull + 1;
      auto next = [&s]() {  // one step of the per-iteration stream
        s ^= s >> 31;
        s *= 0x94D049BB133111EBull;
        s ^= s >> 29;
        return s;
      };
      for (int i = 0; i < opt.eikonal_points; ++i) {
        P.row(i) = samples.row(Index(next() % std::uint64_t(samples.rows())));
      }
      const SdfOutput so = model.sdf_forward(constant(P), true);
      const Var<float> eik = eikonal_loss(so.gradient);
      check_finite(eik.item(), "Eikonal", it);
      Var<float> step_loss = scale(eik, opt.eikonal_weight);
      float pres = 0;
      if (original) {
        Tensorf A(anchors.empty() ? 0 : opt.preserve_points, 3);
        for (Index i = 0; i < A.rows(); ++i) {
          const std::uint64_t r = next();
          const Index v = anchors[std::size_t(r % std::uint64_t(anchors.size()))];
          const float t = (float(double(r >> 11) * 0x1.0p-53) * 2 - 1) * opt.preserve_band;
          A.row(i) = source.V.row(v) + t * source_normals.row(v);
        }
        // Free-space points: uniform in the root cube, outside the box (at most 8 tries each).
        const int n_free = std::max(1, opt.preserve_points / 4);
        std::vector<Eigen::Vector3f> fp;
        for (int i = 0; i < n_free; ++i)
          for (int t = 0; t < 8; ++t) {
            Eigen::Vector3f x;
            for (int c = 0; c < 3; ++c) x[c] = (float(double(next() >> 11) * 0x1.0p-53) * 2 - 1) * half;
            if (!box.contains(x)) {
              fp.push_back(x);
              break;
            }
          }
        Var<float> lp = constant(Tensorf(Tensorf::Zero(1, 1)));
        if (A.rows() > 0) {
          SdfOutput ref;
          {
            NoGrad off;
            ref = original->sdf_forward(constant(A), false);
          }
          const SdfOutput cur = model.sdf_forward(constant(A), false);
          lp = add(mean(square(sub(cur.sdf, constant(ref.sdf.value())))),
                   mean(square(sub(cur.feature, constant(ref.feature.value())))));
        }
        if (!fp.empty()) {
          // Hinge: the sdf may not fall below min(f0, preserve_clearance) there (may rise: free to clear).
          Tensorf F(Index(fp.size()), 3);
          for (std::size_t i = 0; i < fp.size(); ++i) F.row(Index(i)) = fp[i].transpose();
          Tensorf floor_v;
          {
            NoGrad off;
            floor_v = original->sdf_forward(constant(F), false).sdf.value().cwiseMin(opt.preserve_clearance);
          }
          const SdfOutput cur = model.sdf_forward(constant(F), false);
          lp = add(lp, mean(square(relu(sub(constant(floor_v), cur.sdf)))));
        }
        pres = lp.item();
        check_finite(pres, "preservation", it);
        step_loss = add(step_loss, scale(lp, opt.preserve_weight));
      }
      backward(step_loss);
      adam.step();
      if (progress) {
        GeometryEditProgress p;
        p.depth = depth;
        p.iter = it + 1;
        p.iters = total;
        p.chamfer = L.item();
        p.eikonal = eik.item();
        p.preserve = pres;
        p.nodes = g.nodes;
        p.evaluated = evaluated;
        p.vertices = r.V.rows();
        progress(p);
      }
    }
  }
  for (const auto& p : sdf_params)
    if (!p.value().allFinite()) throw Error("geometry edit: the SDF network's parameters became NaN or Inf; nothing is written");
  std::tie(rep.chamfer_after, rep.vertex_chamfer_after) = measure(model, finest, target, samples, tree, opt.seed);
  return rep;
}

}  // namespace mneu::optim
