#include <mneu/optim/edit.hpp>

#include <algorithm>

#include <mneu/core/error.hpp>
#include <mneu/core/sysinfo.hpp>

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
  if (opt.mode != EditMode::Geometry && rep.painted == 0) warn("no painted vertices detected");
  return diff;
}

}  // namespace

EditReport edit(NeusModel& model, const Mesh& source, const Mesh& target, const EditOptions& opt, const EditCallbacks& cb) {
  const double t0 = now_seconds();
  check_inputs(source, target, opt);
  EditReport rep;
  rep.mode = opt.mode;
  rep.geometry_options = opt.geometry;
  rep.colour_options = opt.colour;
  const EditDiff diff = match(source, target, opt, rep, cb);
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
    const std::vector<Camera> cams = opt.cameras.empty() ? sphere_cameras(32, 2.5, 256, 256, 0.9) : opt.cameras;
    rep.colour = colour_edit(model, target, opt.painted.empty() ? diff.painted : opt.painted, cams, opt.colour, cb.colour);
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
