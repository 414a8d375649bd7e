// optim/edit_grid.cpp: the graded octree grid of an edit (dense surface samples, the edited region at
// full depth, the rest at the deepest depth that fits the node budget) and dense colour vertices on it.
#include <mneu/optim/edit_grid.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>
#include <string>

#include <mneu/core/error.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/sample.hpp>
#include <mneu/octree/octree_tets.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

[[noreturn]] void fail(const std::string& where, const std::string& what) { throw Error("edit grid", where, what); }

void check_options(int depth, const EditGridOptions& o) {
  if (depth < 1 || depth > kOctreeMaxDepth)
    fail("depth", std::to_string(depth) + ", expected 1.." + std::to_string(kOctreeMaxDepth));
  if (o.octree_k < 1) fail("options", "octree_k " + std::to_string(o.octree_k) + ", expected >= 1");
  if (o.band < 0) fail("options", "band " + std::to_string(o.band) + ", expected >= 0");
  if (!(o.samples_per_cell > 0) || !std::isfinite(o.samples_per_cell))
    fail("options", "samples_per_cell " + std::to_string(o.samples_per_cell) + ", expected a finite value > 0");
  if (o.max_nodes < 0) fail("options", "max_nodes " + std::to_string(o.max_nodes) + ", expected >= 0 (0: no budget)");
  if (!(o.root_size > 0) || !std::isfinite(o.root_size))
    fail("options", "root_size " + std::to_string(o.root_size) + ", expected a finite value > 0");
  if (!std::isfinite(o.region_margin)) fail("options", "region_margin is not finite");
  if (!o.root_centre.allFinite()) fail("options", "root_centre is not finite");
}

// Every vertex of a face of m inside the root cube (its samples then are too).
void check_inside(const Mesh& m, const char* what, const EditGridOptions& o) {
  const float half = 0.5f * o.root_size;
  for (Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      const Index v = m.F(f, k);
      if (((m.V.row(v).transpose() - o.root_centre).array().abs() <= half).all()) continue;
      char b[200];
      std::snprintf(b, sizeof b, "lies outside the octree's root cube, side %g centred at (%g, %g, %g) in NeuS space",
                    double(o.root_size), double(o.root_centre.x()), double(o.root_centre.y()), double(o.root_centre.z()));
      fail(std::string(what) + ", vertex " + std::to_string(v), b);
    }
}

// Faces of one mesh, split by whether a vertex lies within `margin` of a changed point.
struct FaceSplit {
  std::vector<Index> region, rest;
  double region_area = 0, rest_area = 0;
};

double face_area(const Mesh& m, Index f) {
  const Eigen::Vector3d a = m.V.row(m.F(f, 0)).cast<double>().transpose();
  const Eigen::Vector3d b = m.V.row(m.F(f, 1)).cast<double>().transpose();
  const Eigen::Vector3d c = m.V.row(m.F(f, 2)).cast<double>().transpose();
  return 0.5 * (b - a).cross(c - a).norm();
}

// Per vertex of V: within `margin` of a point of `changed` (none when changed is empty).
std::vector<char> near_changed(const Tensor<float>& V, const KdTree<float>* changed, float margin) {
  std::vector<char> near(std::size_t(V.rows()), 0);
  if (!changed || V.rows() == 0) return near;
  std::vector<Index> idx;
  std::vector<float> d2;
  changed->nearest(V, idx, d2);
  for (std::size_t i = 0; i < near.size(); ++i) near[i] = d2[i] <= margin * margin;
  return near;
}

FaceSplit split_faces(const Mesh& m, const KdTree<float>* changed, float margin) {
  const std::vector<char> near = near_changed(m.V, changed, margin);
  FaceSplit s;
  for (Index f = 0; f < m.F.rows(); ++f) {
    const bool in = near[std::size_t(m.F(f, 0))] || near[std::size_t(m.F(f, 1))] || near[std::size_t(m.F(f, 2))];
    (in ? s.region : s.rest).push_back(f);
    (in ? s.region_area : s.rest_area) += face_area(m, f);
  }
  return s;
}

// Area-uniform samples of the given faces at `density` samples per unit area (0 x 3 for no area).
Tensor<float> sample_faces(const Mesh& m, const std::vector<Index>& faces, double area, double density,
                           std::uint64_t seed, const EditGridOptions& opt, const char* what) {
  if (faces.empty() || !(area > 0)) return Tensor<float>(0, 3);
  const double n = std::ceil(area * density);
  if (n > double(opt.max_samples))
    fail(what, "needs " + std::to_string(std::int64_t(n)) + " surface samples, more than max_samples " +
                   std::to_string(opt.max_samples) + ": lower the octree depth or samples_per_cell");
  Mesh sub;
  sub.V = m.V;
  sub.F.resize(Index(faces.size()), 3);
  for (std::size_t i = 0; i < faces.size(); ++i) sub.F.row(Index(i)) = m.F.row(faces[i]);
  Tensor<float> P = sample_surface(sub, std::int64_t(n), seed);
  // Faces lie in the root cube (check_inside); a sample's float rounding must not take it out.
  const Eigen::Array3f lo = opt.root_centre.array() - 0.5f * opt.root_size, hi = opt.root_centre.array() + 0.5f * opt.root_size;
  for (Index i = 0; i < P.rows(); ++i) P.row(i) = P.row(i).array().max(lo.transpose()).min(hi.transpose());
  return P;
}

double cells_per_area(const EditGridOptions& opt, int depth) {
  const double h = double(opt.root_size) / double(std::int64_t(1) << depth);
  return double(opt.samples_per_cell) / (h * h);
}

}  // namespace

Tensor<float> changed_points(const Mesh& source, const Mesh& target, const EditDiff& diff) {
  if (diff.target.size() != std::size_t(target.V.rows()) || diff.source.size() != std::size_t(source.V.rows()) ||
      diff.painted.size() != diff.target.size())
    fail("edit diff", "its labels do not match the meshes' vertex counts (was it made from these meshes?)");
  std::vector<Index> t, s;
  for (Index i = 0; i < target.V.rows(); ++i)
    if (diff.target[std::size_t(i)] != TargetLabel::Unchanged || diff.painted[std::size_t(i)]) t.push_back(i);
  for (Index i = 0; i < source.V.rows(); ++i)
    if (diff.source[std::size_t(i)] != SourceLabel::Unchanged) s.push_back(i);
  Tensor<float> P(Index(t.size() + s.size()), 3);
  for (std::size_t i = 0; i < t.size(); ++i) P.row(Index(i)) = target.V.row(t[i]);
  for (std::size_t i = 0; i < s.size(); ++i) P.row(Index(t.size() + i)) = source.V.row(s[i]);
  return P;
}

EditGrid edit_grid(const Mesh& source, const Mesh& target, const Tensor<float>& changed, int depth,
                   const EditGridOptions& opt) {
  check_options(depth, opt);
  // No source: the target's surface is all there is (sampled as the rest, nothing is "changed").
  if (source.V.rows() == 0) return edit_grid(target, target, Tensor<float>(0, 3), depth, opt);
  validate_mesh(source, "source mesh");
  validate_mesh(target, "target mesh");
  check_inside(source, "source mesh", opt);
  check_inside(target, "target mesh", opt);
  if (changed.rows() > 0 && changed.cols() != 3) fail("changed points", "expected #C x 3");
  EditGrid g;
  g.depth = depth;
  const double h = double(opt.root_size) / double(std::int64_t(1) << depth);
  g.cell = float(h);
  g.region_margin = opt.region_margin >= 0
                        ? opt.region_margin
                        : float(2 * std::max(mean_edge_length(source), mean_edge_length(target)) + 2 * h);
  std::optional<KdTree<float>> tree;
  if (changed.rows() > 0) tree.emplace(changed, "changed points");
  const KdTree<float>* ct = tree ? &*tree : nullptr;
  const FaceSplit fs = split_faces(source, ct, g.region_margin), ft = split_faces(target, ct, g.region_margin);
  // The edited region of both meshes at depth L; the target's other faces lie on the source's.
  const double dl = cells_per_area(opt, depth);
  const Tensor<float> rs = sample_faces(source, fs.region, fs.region_area, dl, opt.seed * 4 + 1, opt, "source mesh");
  const Tensor<float> rt = sample_faces(target, ft.region, ft.region_area, dl, opt.seed * 4 + 2, opt, "target mesh");
  g.region_samples = rs.rows() + rt.rows();
  const OctreeOptions oo{.max_depth = depth, .min_points = opt.octree_k, .band = opt.band};
  const Eigen::Vector3d root_min = opt.root_centre.cast<double>() - Eigen::Vector3d::Constant(0.5 * double(opt.root_size));
  for (int rd = depth; rd >= 0; --rd) {
    // A smooth surface of area A crosses about A / (sqrt(2) h^2) or more cells of side h (a plane section
    // of a cube has at most sqrt(2) h^2): a rest depth whose estimate is twice the budget is not tried.
    const double hr = double(opt.root_size) / double(std::int64_t(1) << rd);
    if (opt.max_nodes > 0 && rd > 0 && fs.rest_area / (std::sqrt(2.0) * hr * hr) > 2.0 * double(opt.max_nodes)) continue;
    const Tensor<float> rest = rd == 0 ? Tensor<float>(0, 3)
                                       : sample_faces(source, fs.rest, fs.rest_area, cells_per_area(opt, rd),
                                                      opt.seed * 4 + 3, opt, "source mesh");
    const Octree tree_rd = Octree::build_graded({{&rs, depth}, {&rt, depth}, {&rest, rd}}, oo, root_min, double(opt.root_size));
    const OctreeStats st = octree_tet_counts(tree_rd);
    g.tried_nodes.push_back(st.nodes);
    if (opt.max_nodes > 0 && st.nodes > opt.max_nodes && rd > 0) continue;
    g.rest_depth = rd;
    g.rest_samples = rest.rows();
    g.over_budget = opt.max_nodes > 0 && st.nodes > opt.max_nodes;
    std::vector<std::int32_t> tet_leaf;
    g.tm = octree_tets(tree_rd, &g.stats, &tet_leaf);
    g.tet_level.resize(tet_leaf.size());
    for (std::size_t t = 0; t < tet_leaf.size(); ++t) g.tet_level[t] = std::int8_t(tree_rd.leaves()[std::size_t(tet_leaf[t])].level);
    break;
  }
  return g;
}

EditGrid edit_grid(const Mesh& source, const Mesh& target, int depth, const EditGridOptions& opt) {
  check_options(depth, opt);
  if (source.V.rows() == 0) return edit_grid(source, target, Tensor<float>(0, 3), depth, opt);
  const EditDiff diff = classify_edit(source, target);
  return edit_grid(source, target, changed_points(source, target, diff), depth, opt);
}

DenseColourVertices dense_colour_vertices(const NeusModel& model, const Mesh& source, const Mesh& target,
                                          const std::vector<std::uint8_t>& colour_targets, int depth,
                                          const EditGridOptions& opt) {
  if (!target.has_colors()) fail("target mesh", "has no vertex colours to transfer");
  if (colour_targets.size() != std::size_t(target.V.rows()))
    fail("colour targets", std::to_string(colour_targets.size()) + " flags for " + std::to_string(target.V.rows()) +
                               " target vertices");
  std::vector<Index> flagged;
  for (std::size_t i = 0; i < colour_targets.size(); ++i)
    if (colour_targets[i]) flagged.push_back(Index(i));
  DenseColourVertices out;
  if (flagged.empty()) return out;
  Tensor<float> changed(Index(flagged.size()), 3);
  for (std::size_t i = 0; i < flagged.size(); ++i) changed.row(Index(i)) = target.V.row(flagged[i]);
  const EditGrid g = edit_grid(source, target, changed, depth, opt);
  out.grid_nodes = g.stats.nodes;
  out.rest_depth = g.rest_depth;
  const std::vector<float> values = evaluate_nodes(model, g.tm.nodes);
  const MarchingTetsResult r = marching_tets(g.tm, values.data(), 0.f);
  // The extracted faces near the colour targets, their vertices renumbered in first-use order.
  const KdTree<float> ct(changed, "colour targets");
  const std::vector<char> near = near_changed(r.V, &ct, g.region_margin);
  std::vector<Index> remap(std::size_t(r.V.rows()), -1), used;
  std::vector<Index> faces;
  for (Index f = 0; f < r.F.rows(); ++f) {
    if (!(near[std::size_t(r.F(f, 0))] && near[std::size_t(r.F(f, 1))] && near[std::size_t(r.F(f, 2))])) continue;
    faces.push_back(f);
    for (int k = 0; k < 3; ++k)
      if (remap[std::size_t(r.F(f, k))] < 0) remap[std::size_t(r.F(f, k))] = Index(used.size()), used.push_back(r.F(f, k));
  }
  Mesh& m = out.mesh;
  m.V.resize(Index(used.size()), 3);
  for (std::size_t i = 0; i < used.size(); ++i) m.V.row(Index(i)) = r.V.row(used[i]);
  m.F.resize(Index(faces.size()), 3);
  for (std::size_t i = 0; i < faces.size(); ++i)
    for (int k = 0; k < 3; ++k) m.F(Index(i), k) = std::int32_t(remap[std::size_t(r.F(faces[i], k))]);
  // Every kept vertex lies within the region margin of a colour target: no distance limit.
  TransferredTargets t = transfer_targets(target, colour_targets, m.V, std::numeric_limits<float>::infinity());
  m.C = std::move(t.colours);
  out.painted = std::move(t.flags);
  return out;
}

TransferredTargets transfer_targets(const Mesh& target, const std::vector<std::uint8_t>& target_flags,
                                    const Tensor<float>& V, float max_distance) {
  if (!target.has_colors()) fail("target mesh", "has no vertex colours to transfer");
  if (target_flags.size() != std::size_t(target.V.rows()))
    fail("colour targets", std::to_string(target_flags.size()) + " flags for " + std::to_string(target.V.rows()) +
                               " target vertices");
  TransferredTargets out;
  out.colours.resize(V.rows(), 4);
  out.flags.assign(std::size_t(V.rows()), 0);
  if (V.rows() == 0) return out;
  const std::vector<SurfacePoint> cp = closest_surface_points(target, V);
  const float far2 = max_distance * max_distance;
  for (Index i = 0; i < V.rows(); ++i) {
    const SurfacePoint& p = cp[std::size_t(i)];
    Eigen::RowVector4f c = Eigen::RowVector4f::Zero();
    int corner = 0;
    for (int k = 0; k < 3; ++k) {
      c += p.bary[k] * target.C.row(target.F(p.face, k));
      if (p.bary[k] > p.bary[corner]) corner = k;
    }
    out.colours.row(i) = c.cwiseMax(0.f).cwiseMin(1.f);
    if (p.d2 <= far2) out.flags[std::size_t(i)] = target_flags[std::size_t(target.F(p.face, corner))];
  }
  return out;
}

void append_dense_vertices(Mesh& target, std::vector<std::uint8_t>& painted, const DenseColourVertices& dense) {
  if (painted.size() != std::size_t(target.V.rows()))
    fail("colour targets", std::to_string(painted.size()) + " flags for " + std::to_string(target.V.rows()) +
                               " target vertices");
  if (!target.has_colors()) fail("target mesh", "has no vertex colours");
  const Mesh& d = dense.mesh;
  const Index nv = target.V.rows(), nf = target.F.rows();
  target.V.conservativeResize(nv + d.V.rows(), 3);
  target.V.bottomRows(d.V.rows()) = d.V;
  target.C.conservativeResize(nv + d.V.rows(), 4);
  target.C.bottomRows(d.V.rows()) = d.C;
  target.F.conservativeResize(nf + d.F.rows(), 3);
  target.F.bottomRows(d.F.rows()) = d.F.array() + std::int32_t(nv);
  painted.insert(painted.end(), dense.painted.begin(), dense.painted.end());
  target.scalars.clear();  // the supervision reads positions, faces and colours; the dense vertices have no scalars
}

}  // namespace mneu::optim
