#include <mneu/optim/edit.hpp>

#include <algorithm>
#include <cstdio>

#include <mneu/core/error.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/optim/edit_grid.hpp>
#include <mneu/optim/geometry_editor.hpp>

namespace mneu::optim {

const char* to_string(EditMode m) {
  switch (m) {
    case EditMode::Geometry: return "geometry";
    case EditMode::Colour: return "color";
    case EditMode::Both: return "both";
  }
  return "?";
}

EditMode edit_mode(const std::string& name) {
  for (EditMode m : {EditMode::Geometry, EditMode::Colour, EditMode::Both})
    if (name == to_string(m)) return m;
  throw Error("edit mode", name, "unknown (expected geometry, color or both)");
}

namespace {

void check_inputs(const Mesh& source, const Mesh& target, const EditOptions& opt) {
  validate_mesh(source, "source mesh");
  validate_mesh(target, "target mesh");
  if (opt.mode != EditMode::Geometry && !target.has_colors())
    throw Error("target mesh", "", std::string("has no vertex colours: a colour edit (mode ") + to_string(opt.mode) +
                                       ") needs a painted mesh");
  if (!opt.painted.empty() && opt.painted.size() != std::size_t(target.V.rows()))
    throw Error("edit: one painted flag per target vertex expected");
  if (opt.region.rows() > 0 && opt.region.cols() != 3) throw Error("edit: the edited region must be M x 3 points");
  if (opt.colour_depth < 0 || opt.colour_depth > 16) throw Error("edit: the colour octree depth must be 0 (off) to 16");
}

// Step 1: what changed, and the warnings a user should see before hours of work.
EditDiff match(const Mesh& source, const Mesh& target, const EditOptions& opt, EditReport& rep, const EditCallbacks& cb) {
  EditDiff diff = classify_edit(source, target, opt.match);
  rep.summary = diff.summary();
  rep.unchanged = diff.unchanged;
  rep.moved = diff.moved;
  rep.added = diff.added;
  rep.removed = diff.removed;
  rep.painted = opt.painted.empty() ? diff.n_painted : std::int64_t(std::count(opt.painted.begin(), opt.painted.end(), 1));
  auto warn = [&](const std::string& w) {
    if (cb.warning) cb.warning(w);
  };
  if (diff.empty() && opt.painted.empty()) warn("no change detected between the source and the target mesh");
  if (opt.mode != EditMode::Colour && diff.moved + diff.added + diff.removed == 0)
    warn("no geometry change detected; the geometry stage will only refit the surface");
  // After a geometry stage the colours of new geometry are targets as well (add-then-paint).
  const bool new_geometry = opt.mode == EditMode::Both && diff.moved + diff.added > 0;
  if (opt.mode != EditMode::Geometry && rep.painted == 0 && !new_geometry) warn("no painted vertices detected");
  return diff;
}

// Edited target vertices outside the unit sphere of a model with a background NeRF: that network
// renders the space there, so the edit would not show. A warning, or with opt.strict an Error.
void check_visible(const NeusModel& model, const Mesh& target, const EditDiff& diff, const EditOptions& opt,
                   const EditCallbacks& cb) {
  if (!model.config().nerf.enabled) return;
  std::int64_t n = 0, edited = 0;
  double r_max = 0;
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < target.V.rows(); ++i) {
    const bool changed = diff.target[std::size_t(i)] != TargetLabel::Unchanged || diff.painted[std::size_t(i)] ||
                         (!opt.painted.empty() && opt.painted[std::size_t(i)]);
    if (!changed) continue;
    ++edited;
    const double r = target.V.row(i).cast<double>().norm();
    if (r <= 1.0) continue;
    ++n;
    r_max = std::max(r_max, r);
    c += target.V.row(i).cast<double>().transpose();
  }
  if (n == 0) return;
  c /= double(n);
  char m[400];
  std::snprintf(m, sizeof m,
                "%lld of %lld edited target vertices lie outside the unit sphere (NeuS space: up to radius %.3g, around "
                "(%.3g, %.3g, %.3g)); this model has a background NeRF, which renders everything outside the sphere, so "
                "the edit will not show there",
                (long long)n, (long long)edited, r_max, c.x(), c.y(), c.z());
  if (opt.strict) throw Error("target mesh", std::to_string(n) + " vertices", std::string(m) + " (strict)");
  if (cb.warning) cb.warning(m);
}

// Per target vertex: 2 new geometry (moved or added: an added part, a reshaped one; its colours are
// targets too once the geometry stage made it), 1 painted (its colour changed), 0 otherwise.
std::vector<std::uint8_t> target_flags(const EditDiff& diff, const EditOptions& opt, bool new_geometry) {
  std::vector<std::uint8_t> f = opt.painted.empty() ? diff.painted : opt.painted;
  for (std::size_t i = 0; i < f.size(); ++i) {
    f[i] = f[i] ? 1 : 0;
    if (new_geometry && diff.target[i] != TargetLabel::Unchanged) f[i] = 2;
  }
  return f;
}

// The colour stage's mesh after a geometry stage (the paper's two steps: the colours go onto the edited
// field's surface): the field's mesh on the finest octree grid, its colours and flags transferred from
// the target (transfer_targets; flag 0 where the field's surface stayed farther than two finest cells
// from the target).
Mesh edited_field_mesh(const NeusModel& model, const Mesh& source, const Mesh& target,
                       const std::vector<std::uint8_t>& tflags, const GeometryEditOptions& go,
                       std::vector<std::uint8_t>& flags) {
  const EditGrid g = edit_grid(source, target, go.depths.back(), go);
  const std::vector<float> values = evaluate_nodes(model, g.tm.nodes);
  const MarchingTetsResult r = marching_tets(g.tm, values.data(), 0.f);
  if (r.F.rows() == 0) throw Error("edit: the edited field has no surface for the colour stage");
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  TransferredTargets t = transfer_targets(target, tflags, m.V, 2 * g.cell);
  m.C = std::move(t.colours);
  flags = std::move(t.flags);
  return m;
}

// A colour-only edit's supervised mesh with colour_depth: the target plus the model's surface on the
// octree refined at the colour targets, coloured from the target (dense_colour_vertices).
void add_dense_colour_vertices(const NeusModel& model, const Mesh& source, const Mesh& target, const EditOptions& opt,
                               Mesh& coloured, std::vector<std::uint8_t>& flags, EditReport& rep) {
  const DenseColourVertices d = dense_colour_vertices(model, source, target, flags, opt.colour_depth,
                                                      grid_options(opt.geometry));
  append_dense_vertices(coloured, flags, d);
  rep.dense_colour_vertices = d.mesh.V.rows();
}

}  // namespace

std::vector<Camera> edit_sphere_cameras(int views) { return sphere_cameras(views, 2.5, 256, 256, 0.9); }

void paper_choices(EditOptions& opt) {
  opt.colour_depth = opt.geometry.depths.empty() ? 0 : opt.geometry.depths.back();
  opt.geometry.preserve_weight = 0;
  opt.geometry.refresh_every = 1;
  opt.colour.loss = ColourLoss::Vertex;
  opt.colour.keep_unpainted_renders = false;
}

EditReport edit(NeusModel& model, const Mesh& source, const Mesh& target, const EditOptions& opt, const EditCallbacks& cb) {
  const double t0 = now_seconds();
  check_inputs(source, target, opt);
  EditReport rep;
  rep.mode = opt.mode;
  rep.geometry_options = opt.geometry;
  rep.colour_options = opt.colour;
  const EditDiff diff = match(source, target, opt, rep, cb);
  check_visible(model, target, diff, opt, cb);
  auto stage = [&](const char* name) {
    if (cb.stage) cb.stage(name, rep);
  };
  stage("match");
  std::optional<NeusModel> before;
  if (opt.measure_preservation) before.emplace(model.clone());
  if (opt.mode != EditMode::Colour) {
    const double t = now_seconds();
    rep.geometry = geometry_edit(model, source, target, opt.geometry, cb.geometry);
    rep.seconds_geometry = now_seconds() - t;
    stage("geometry");
  }
  if (opt.mode != EditMode::Geometry) {
    const double t = now_seconds();
    const std::vector<Camera> cams = opt.cameras.empty() ? edit_sphere_cameras() : opt.cameras;
    const bool after_geometry = opt.mode == EditMode::Both;
    const std::vector<std::uint8_t> tflags = target_flags(diff, opt, after_geometry);
    std::vector<std::uint8_t> flags = tflags;
    Mesh coloured = after_geometry ? edited_field_mesh(model, source, target, tflags, opt.geometry, flags) : target;
    if (!after_geometry && opt.colour_depth > 0) add_dense_colour_vertices(model, source, target, opt, coloured, flags, rep);
    rep.colour_vertices = coloured.V.rows();
    rep.colour = colour_edit(model, coloured, flags, cams, opt.colour, cb.colour);
    rep.seconds_colour = now_seconds() - t;
    stage("colour");
  }
  if (before) {
    const double t = now_seconds();
    const Tensorf region = opt.region.rows() > 0 ? opt.region : edit_region_points(source, target, diff);
    rep.preservation = preservation_psnr(*before, model, region, opt.preservation);
    rep.seconds_metrics = now_seconds() - t;
    stage("metrics");
  }
  rep.seconds = now_seconds() - t0;
  return rep;
}

}  // namespace mneu::optim
