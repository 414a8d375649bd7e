#pragma once
// optim/edit.hpp: an edit end to end, as `mneu edit`, `mneu demo` and `mneu bench edit` run it, and its
// report with the one JSON schema they all write (and `mneu batch` reads back).
//
// edit(model, source, target, opt):
//   1. match: what changed between the source mesh and the target (mesh/edit_match.hpp), or the painted
//      flags and region a scripted edit gives;
//   2. geometry (mode geometry or both): the SDF network to the target's surface (geometry_edit.hpp);
//   3. colour (mode color or both): the colour network to the painted colours (colour_edit.hpp); after a
//      geometry stage (mode both, the paper's two steps) on the edited field's mesh (the finest octree
//      grid's), its colours and painted flags taken from the target at each vertex's closest point, the
//      colours of new geometry (moved or added target vertices) included (add-then-paint); on the
//      target mesh itself otherwise;
//   4. metrics: preservation PSNR of the source and edited models' renders away from the edit
//      (metrics.hpp), unless opt.measure_preservation is off.
// Checks every input before any optimisation; throws Error (the model then partly trained: do not
// save it) when a stage fails.
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/optim/colour_edit.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/metrics.hpp>

namespace mneu::optim {

enum class EditMode { Geometry, Colour, Both };
const char* to_string(EditMode m);            // "geometry", "color", "both"
EditMode edit_mode(const std::string& name);  // the inverse; Error on anything else

// The colour stage's cameras without a dataset: `views` cameras on a sphere of radius 2.5 around the
// origin (field/camera.hpp: sphere_cameras), 256 x 256.
inline constexpr int kEditViews = 32;
std::vector<Camera> edit_sphere_cameras(int views = kEditViews);

struct EditOptions {
  EditMode mode = EditMode::Geometry;
  EditMatchOptions match;
  GeometryEditOptions geometry;
  ColourEditOptions colour;
  // The colour stage's cameras (the augmentation cameras are added to them); empty: edit_sphere_cameras().
  std::vector<Camera> cameras;
  // A colour-only edit supervises the target's vertices and, with colour_depth > 0, also the vertices of
  // the model's own surface extracted on an octree refined at the colour targets to that depth (paper
  // Sec. 3.4: fine colour edits need dense vertices; optim/edit_grid.hpp dense_colour_vertices), their
  // target colours transferred from the target mesh. 0: the target's vertices only. (An edit of mode
  // both already colours the edited field's mesh on the finest octree grid.)
  int colour_depth = 0;
  bool measure_preservation = true;
  PreservationOptions preservation;
  // A scripted edit knows what it changed: the painted target vertices (#target V; empty: those
  // classify_edit finds) and the edited region's points (M x 3; 0 rows: edit_region_points of the match).
  std::vector<std::uint8_t> painted;
  Tensorf region;
  // Edited target vertices outside the unit sphere of a model with a background NeRF (rendered by that
  // network, so the edit would not show): a warning, or with strict an Error before any work.
  bool strict = false;
};

struct EditReport {
  EditMode mode = EditMode::Geometry;
  std::string summary;  // EditDiff::summary(): what the match found
  std::int64_t unchanged = 0, moved = 0, added = 0, removed = 0, painted = 0;
  std::optional<GeometryEditReport> geometry;
  std::optional<ColourEditReport> colour;
  std::int64_t colour_vertices = 0;  // of the mesh the colour stage supervised
  std::int64_t dense_colour_vertices = 0;  // of them, from the colour_depth octree (colour mode)
  std::optional<PreservationReport> preservation;
  // The options the stages ran with (recorded in the JSON).
  GeometryEditOptions geometry_options;
  ColourEditOptions colour_options;
  double seconds_geometry = 0, seconds_colour = 0, seconds_metrics = 0, seconds = 0;

  // The schema (keys present only for the stages that ran):
  //   mode, edit (the summary), diff {unchanged, moved, added, removed, painted};
  //   geometry: chamfer_before, chamfer_after, chamfer_ratio, vertex_chamfer_before, vertex_chamfer_after,
  //     depths, iters_per_depth, lr, preserve_weight, refresh_every, node_schedule (band or per-node), octree_nodes_per_depth, node_evaluations, node_evaluations_fraction,
  //     missed_sign_changes, preserve_anchors, full_passes, steps, lr_final, step_backs [{depth, iter,
  //     back_to, reason, lr_before, lr_after}];
  //   colour: painted_error_before, painted_error_after, unpainted_error_before, unpainted_error_after,
  //     painted_pair_error_before, painted_pair_error_after, painted_vertices_seen, colour_pairs,
  //     supervised_pairs, cameras, color_iters, color_lr, color_loss, unpainted_targets, colour_vertices,
  //     dense_colour_vertices,
  //     new_geometry_error_before, new_geometry_error_after, new_geometry_vertices_seen;
  //   preservation: preservation_psnr, preservation_object_psnr, preservation {views, width, height,
  //     radius, margin, pixels_kept, pixels_total, object_pixels_kept, region_points};
  //   with timings (wall time, so not the same from run to run): seconds, geometry_seconds,
  //     colour_seconds, colour_cache_seconds, colour_seconds_per_iter, metrics_seconds.
  // Without timings the same inputs give the same bytes, whatever the thread count.
  nlohmann::json to_json(bool timings = false) const;
};

// One line from a report's JSON (the schema above): "surface Chamfer a -> b (rx); painted error ...;
// preservation p dB". Reads only the keys present; for logs and `mneu batch`'s summary.
std::string edit_summary_line(const nlohmann::json& report);

struct EditCallbacks {
  std::function<void(const GeometryEditProgress&)> geometry;
  std::function<void(const ColourEditProgress&)> colour;
  // A stage finished ("match", "geometry", "colour", "metrics"): the report so far.
  std::function<void(const std::string& stage, const EditReport&)> stage;
  // A warning about the inputs (no change detected, ...), one line.
  std::function<void(const std::string&)> warning;
};

// The paper's choices where mneu's defaults differ (README, "mneu and the paper"): no preservation term,
// every octree node evaluated at every step, the colour loss on vertex colours, unpainted vertices held
// to their vertex colours, a colour-only edit on the octree's vertices at the painted region too
// (colour_depth = the finest geometry depth).
void paper_choices(EditOptions& opt);

// source, target: valid meshes in NeuS space (the target with colours for a colour stage).
EditReport edit(NeusModel& model, const Mesh& source, const Mesh& target, const EditOptions& opt,
                const EditCallbacks& cb = {});

}  // namespace mneu::optim
