// mneu edit: propagate an edit of the extracted mesh back into the field (geometry mode so far).
#include <cstdio>

#include <nlohmann/json.hpp>

#include "core/atomic_file.hpp"
#include "field/model.hpp"
#include "mesh/edit_match.hpp"
#include "mesh/ply.hpp"
#include "mesh/space.hpp"
#include "field/camera.hpp"
#include "field/dataset.hpp"
#include "optim/colour_edit.hpp"
#include "optim/geometry_edit.hpp"
#include "tools/cli/common.hpp"
#include "tools/cli/io_util.hpp"
#include "tools/cli/progress.hpp"

namespace mneu::cli {
namespace {

struct Opts {
  std::string model, target, source, out, mode = "geometry", metrics;
  std::vector<int> depths{7, 8, 9};
  int iters = 100, k = 8, band = 1, color_iters = 300, views = 32;
  std::string dataset;
  double lr = 1e-3;
  float eikonal = 1e-4f;
  bool force = false;
};

int run(const Opts& o, const Globals& g) {
  if (o.mode != "geometry" && o.mode != "color" && o.mode != "both")
    throw UsageError("--mode must be geometry, color or both");
  if (o.source.empty()) throw UsageError("--source source.ply is required (the mesh mneu extracted, before the edit)");
  check_output(o.out, {o.model, o.target, o.source}, o.force);
  if (!o.metrics.empty()) check_output(o.metrics, {o.model, o.target, o.source}, o.force);
  NeusModel model = load_model(o.model);
  Mesh source = read_mesh(o.source), target = read_mesh(o.target);
  // Meshes come back in the space mneu wrote them in (PLY comments): map them into NeuS space.
  to_neus_space(source, model.config().scale_mat, o.source);
  to_neus_space(target, model.config().scale_mat, o.target);
  validate_mesh(source, o.source);
  validate_mesh(target, o.target);
  const EditDiff diff = classify_edit(source, target);
  if (!g.quiet) std::printf("%s\n", diff.summary().c_str());
  nlohmann::json metrics{{"mode", o.mode}, {"edit", diff.summary()}};
  if (o.mode != "color") {
    optim::GeometryEditOptions eo;
    eo.depths = o.depths;
    eo.iters_per_depth = o.iters;
    eo.lr = o.lr;
    eo.eikonal_weight = o.eikonal;
    eo.octree_k = o.k;
    eo.band = o.band;
    eo.seed = g.seed;
    Progress pr("geometry", long(o.depths.size()) * o.iters, g.quiet);
    const auto rep = optim::geometry_edit(model, source, target, eo, [&](const optim::GeometryEditProgress& p) {
      char d[160];
      std::snprintf(d, sizeof d, "depth %d chamfer %.3e eikonal %.3f nodes %lld", p.depth, p.chamfer, p.eikonal,
                    (long long)p.nodes);
      pr.update(p.iter, d);
    });
    pr.done();
    std::printf("mean Chamfer to the target: %.4e before, %.4e after (%.1fx)\n", rep.chamfer_before,
                rep.chamfer_after, rep.chamfer_before / std::max(rep.chamfer_after, 1e-30));
    metrics["chamfer_before"] = rep.chamfer_before;
    metrics["chamfer_after"] = rep.chamfer_after;
    metrics["octree_nodes_per_depth"] = rep.nodes_per_depth;
    metrics["depths"] = o.depths;
  }
  if (o.mode != "geometry") {
    if (!target.has_colors()) throw Error(o.target, "", "has no vertex colours: a colour edit needs a painted mesh");
    if (diff.n_painted == 0 && !g.quiet) std::fprintf(stderr, "mneu: warning: no painted vertices detected\n");
    const std::vector<Camera> cams = o.dataset.empty() ? sphere_cameras(o.views, 2.5, 256, 256, 0.9)
                                                       : read_dataset(o.dataset).cameras;
    optim::ColourEditOptions co;
    co.iters = o.color_iters;
    co.seed = g.seed;
    Progress pr("colour", 1, g.quiet);
    const auto rep = optim::colour_edit(model, target, diff.painted, cams, co);
    pr.done();
    std::printf("mean colour error on painted vertices: %.4f before, %.4f after; elsewhere %.4f -> %.4f\n",
                rep.painted_error_before, rep.painted_error_after, rep.unpainted_error_before, rep.unpainted_error_after);
    metrics["painted_error_before"] = rep.painted_error_before;
    metrics["painted_error_after"] = rep.painted_error_after;
    metrics["unpainted_error_before"] = rep.unpainted_error_before;
    metrics["unpainted_error_after"] = rep.unpainted_error_after;
  }
  save_model(model, o.out);
  std::printf("wrote %s\n", o.out.c_str());
  if (!o.metrics.empty()) write_file_atomic(o.metrics, metrics.dump(2) + "\n");
  return 0;
}

Register reg("edit", "propagate an edit of the mesh into the model (geometry: Chamfer + Eikonal on octree grids; colour: painted vertex colours)",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               sub.add_option("model", o->model, "model file (.safetensors or NeuS .pth)")->required();
               sub.add_option("--target", o->target, "the edited mesh (.ply or .obj, NeuS space)")->required();
               sub.add_option("--source", o->source, "the mesh before the edit (what mneu extract wrote)");
               sub.add_option("-o,--output", o->out, "edited model to write (.safetensors)")->required();
               sub.add_option("--mode", o->mode, "geometry | color | both (geometry, then colour)")->capture_default_str();
               sub.add_option("--color-iters", o->color_iters, "colour: iterations")->capture_default_str();
               sub.add_option("--views", o->views, "colour: cameras on a sphere of radius 2.5")->capture_default_str();
               sub.add_option("--dataset", o->dataset, "colour: use this dataset's cameras instead");
               sub.add_option("--depths", o->depths, "octree depths, coarse to fine")->capture_default_str()->delimiter(',');
               sub.add_option("--iters", o->iters, "iterations per depth")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--lr", o->lr, "Adam learning rate")->capture_default_str();
               sub.add_option("--eikonal", o->eikonal, "Eikonal weight")->capture_default_str();
               sub.add_option("--octree-k", o->k, "a cell with at least K vertices splits")->capture_default_str();
               sub.add_option("--octree-band", o->band, "rings of full-depth cells around vertex cells")->capture_default_str();
               sub.add_option("--metrics", o->metrics, "write metrics as JSON here");
               sub.add_flag("--force", o->force, "overwrite existing outputs");
               return [o, &g] { return run(*o, g); };
             });

}  // namespace
}  // namespace mneu::cli
