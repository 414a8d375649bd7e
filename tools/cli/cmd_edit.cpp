// mneu edit: propagate an edit of the extracted mesh back into the field: geometry (Chamfer + Eikonal on
// octree grids, SDF network only), then colour (painted vertex colours, colour network only, on the
// frozen-density cache). All checks of the inputs run before any optimisation; nothing is written unless
// every stage succeeds.
#include <algorithm>
#include <cstdio>

#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/optim/edit.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "progress.hpp"
#include "view_report.hpp"

namespace mneu::cli {
namespace edit_cmd {  // named: the CLI is a unity build

struct Opts {
  std::string model, target, source, out, mode = "geometry", metrics;
  std::vector<int> depths{7, 8, 9};
  int iters = 100, k = 8, band = 1, views = 32;
  int color_iters = optim::ColourEditOptions{}.iters, color_batch = optim::ColourEditOptions{}.batch;
  double color_lr = optim::ColourEditOptions{}.lr;
  int metrics_views = 6, metrics_size = 64;
  float metrics_margin = 0.1f;
  std::string dataset;
  double lr = 1e-3;
  float eikonal = 1e-4f;
  float preserve = optim::GeometryEditOptions{}.preserve_weight;
  float preserve_clearance = optim::GeometryEditOptions{}.preserve_clearance;
  int refresh_every = optim::GeometryEditOptions{}.refresh_every;
  std::int64_t max_nodes = optim::EditGridOptions{}.max_nodes;
  std::string up = "file", space = "file";
  double color_tol = EditMatchOptions{}.color_tol;
  std::string color_loss = optim::to_string(optim::ColourEditOptions{}.loss);
  std::string unpainted_targets = optim::ColourEditOptions{}.keep_unpainted_renders ? "render" : "vertex";
  bool paper = false, strict = false, force = false;
  // The options --paper sets, unless given (on the command line or in a config file).
  CLI::Option *preserve_opt = nullptr, *refresh_opt = nullptr, *loss_opt = nullptr, *targets_opt = nullptr;
};

// The box the octree covers (NeuS space): a target mostly outside it cannot be reached by the field.
constexpr float kHalf = 1.f;

void check_inside(const Mesh& m, const std::string& name) {
  Eigen::Index outside = 0;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if ((m.V.row(i).array().abs() > kHalf).any()) ++outside;
  if (outside > 0) {
    const Eigen::Vector3f lo = m.V.colwise().minCoeff(), hi = m.V.colwise().maxCoeff();
    char b[256];
    std::snprintf(b, sizeof b,
                  "%lld of %lld vertices lie outside the editable box [-1, 1]^3 of NeuS space (bbox %.3g,%.3g,%.3g .. "
                  "%.3g,%.3g,%.3g); was it saved in another space or scale?",
                  (long long)outside, (long long)m.V.rows(), lo.x(), lo.y(), lo.z(), hi.x(), hi.y(), hi.z());
    throw Error(name, "vertices", b);
  }
}

optim::EditOptions edit_options(const Opts& o, const Globals& g) {
  optim::EditOptions eo;
  eo.mode = optim::edit_mode(o.mode);
  optim::GeometryEditOptions& go = eo.geometry;
  go.depths = o.depths;
  go.iters_per_depth = o.iters;
  go.lr = o.lr;
  go.eikonal_weight = o.eikonal;
  go.preserve_weight = o.preserve;
  go.preserve_clearance = o.preserve_clearance;
  go.octree_k = o.k;
  go.band = o.band;
  go.refresh_every = o.refresh_every;
  go.grid.max_nodes = o.max_nodes;
  go.seed = g.seed;
  optim::ColourEditOptions& co = eo.colour;
  co.iters = o.color_iters;
  co.batch = o.color_batch;
  co.lr = o.color_lr;
  co.seed = g.seed;
  co.loss = optim::colour_loss(o.color_loss);
  co.keep_unpainted_renders = o.unpainted_targets == "render";
  eo.match.color_tol = o.color_tol;
  eo.strict = o.strict;
  if (o.paper) {
    const optim::EditOptions given = eo;
    optim::paper_choices(eo);
    if (o.preserve_opt->count()) go.preserve_weight = given.geometry.preserve_weight;
    if (o.refresh_opt->count()) go.refresh_every = given.geometry.refresh_every;
    if (o.loss_opt->count()) co.loss = given.colour.loss;
    if (o.targets_opt->count()) co.keep_unpainted_renders = given.colour.keep_unpainted_renders;
  }
  if (eo.mode != optim::EditMode::Geometry)
    eo.cameras = o.dataset.empty() ? sphere_cameras(o.views, 2.5, 256, 256, 0.9) : read_cameras(o.dataset).cameras;
  eo.measure_preservation = !o.metrics.empty();
  eo.preservation.views = o.metrics_views;
  eo.preservation.width = eo.preservation.height = o.metrics_size;
  eo.preservation.margin = o.metrics_margin;
  return eo;
}

// What each finished stage prints.
void print_stage(const std::string& stage, const optim::EditReport& r, bool quiet) {
  if (stage == "match" && !quiet) std::printf("%s\n", r.summary.c_str());
  if (stage == "geometry") {
    const auto& g = *r.geometry;
    std::printf("surface Chamfer to the target: %.4e before, %.4e after (%.1fx); loss form (vertices to target "
                "samples) %.4e -> %.4e\n",
                g.chamfer_before, g.chamfer_after, g.chamfer_before / std::max(g.chamfer_after, 1e-30),
                g.vertex_chamfer_before, g.vertex_chamfer_after);
  }
  if (stage == "colour") {
    const auto& c = *r.colour;
    std::printf("colour: %lld pairs from %lld cameras (%lld painted), cache %lld of %lld samples\n", (long long)c.pairs,
                (long long)c.cameras, (long long)c.painted_pairs, (long long)c.cached_samples, (long long)c.total_samples);
    std::printf("mean colour error on painted vertices: %.4f before, %.4f after; elsewhere %.4f -> %.4f\n",
                c.painted_error_before, c.painted_error_after, c.unpainted_error_before, c.unpainted_error_after);
  }
  if (stage == "metrics") {
    const auto& p = *r.preservation;
    std::printf("preservation: PSNR %.2f dB between the source and edited models on %lld of %lld pixels whose rays stay "
                "%.3g from the edit (%d views on a sphere of radius %.2g, %dx%d)\n",
                p.psnr, (long long)p.pixels_kept, (long long)p.pixels_total, double(p.margin), p.views, p.radius, p.width,
                p.height);
    std::printf("preservation on the object's pixels alone (opacity > 0.5): %.2f dB on %lld pixels\n", p.object_psnr,
                (long long)p.object_pixels_kept);
  }
}

int run(const Opts& o, const Globals& g) {
  if (o.mode != "geometry" && o.mode != "color" && o.mode != "both")
    throw UsageError("--mode must be geometry, color or both");
  if (o.source.empty()) throw UsageError("--source source.ply is required (the mesh mneu extracted, before the edit)");
  if (o.depths.empty()) throw UsageError("--depths needs at least one octree depth");
  check_output(o.out, {o.model, o.target, o.source}, o.force);
  if (!o.metrics.empty()) check_output(o.metrics, {o.model, o.target, o.source, o.out}, o.force);
  NeusModel model = load_model(o.model);
  const UpAxis up = parse_up_axis(o.up);
  const MeshSpaceSel space = parse_space_sel(o.space);
  Mesh source = read_mesh(o.source), target = read_mesh(o.target);
  // Meshes come back in the space mneu wrote them in (PLY comments): map them into NeuS space. A target
  // saved by Blender or MeshLab has lost the comments: it is in the source's frame unless --up/--space say.
  inherit_frame(target, source);
  to_neus_space(source, model.config().scale_mat, o.source);
  to_neus_space(target, model.config().scale_mat, o.target, up, space);
  // Every check of the inputs before any work (an empty mesh, NaN vertices, bad faces, a target outside
  // the box, a colour edit without colours): Error naming the file, exit 1, nothing written.
  validate_mesh(source, o.source);
  validate_mesh(target, o.target);
  check_inside(target, o.target);
  if (o.mode != "geometry" && !target.has_colors())
    throw Error(o.target, "", "has no vertex colours: a colour edit (--mode " + o.mode + ") needs a painted mesh");
  const optim::EditOptions eo = edit_options(o, g);
  Progress geo("geometry", long(o.depths.size()) * o.iters, g.quiet), col("colour", o.color_iters, g.quiet);
  optim::EditCallbacks cb;
  cb.geometry = [&](const optim::GeometryEditProgress& p) {
    char d[160];
    std::snprintf(d, sizeof d, "depth %d chamfer %.3e eikonal %.3f preserve %.2e nodes %lld (%lld evaluated)", p.depth,
                  p.chamfer, p.eikonal, p.preserve, (long long)p.nodes, (long long)p.evaluated);
    if (!p.event.empty()) Progress::note(p.event);
    geo.update(p.iter, d);
  };
  cb.colour = [&](const optim::ColourEditProgress& p) {
    char d[64];
    std::snprintf(d, sizeof d, "loss %.3e", p.loss);
    col.update(p.iter, d);
  };
  cb.stage = [&](const std::string& stage, const optim::EditReport& r) {
    if (stage == "geometry") geo.done();
    if (stage == "colour") col.done();
    print_stage(stage, r, g.quiet);
  };
  cb.warning = [](const std::string& w) { std::fprintf(stderr, "mneu: warning: %s\n", w.c_str()); };
  const optim::EditReport rep = optim::edit(model, source, target, eo, cb);
  if (!g.quiet)
    std::printf("edit: %.1f s (geometry %.1f s, colour %.1f s, metrics %.1f s)\n", rep.seconds, rep.seconds_geometry,
                rep.seconds_colour, rep.seconds_metrics);
  save_model(model, o.out);
  std::printf("wrote %s\n", o.out.c_str());
  if (!o.metrics.empty()) {
    write_file_atomic(o.metrics, rep.to_json().dump(2) + "\n");
    std::printf("wrote %s\n", o.metrics.c_str());
  }
  view::write_edit_report(g, o.model, o.source, o.target, o.out, o.metrics);  // --run-dir: DIR/index.html
  return 0;
}

Register reg("edit", "propagate an edit of the mesh into the model (geometry: Chamfer + Eikonal on octree grids; colour: painted vertex colours)",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               sub.add_option("model", o->model, "model file (.safetensors or NeuS .pth)")->required();
               sub.add_option("--target", o->target, "the edited mesh (.ply or .obj)")->required();
               sub.add_option("--source", o->source, "the mesh before the edit (what mneu extract wrote)");
               sub.add_option("-o,--output", o->out, "edited model to write (.safetensors)")->required();
               sub.add_option("--mode", o->mode, "geometry | color | both (geometry, then colour)")->capture_default_str();
               sub.add_option("--color-iters", o->color_iters, "colour: iterations")->capture_default_str()->check(CLI::NonNegativeNumber);
               sub.add_option("--color-batch", o->color_batch, "colour: (vertex, camera) pairs per step")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--color-lr", o->color_lr, "colour: Adam learning rate")->capture_default_str();
               sub.add_option("--views", o->views, "colour: cameras on a sphere of radius 2.5 (plus 30 augmentation cameras)")->capture_default_str();
               sub.add_option("--dataset", o->dataset, "colour: use this dataset's cameras instead (NeRF-synthetic or NeuS/IDR "
                              "folder)");
               sub.add_option("--depths", o->depths, "octree depths, coarse to fine")->capture_default_str()->delimiter(',');
               sub.add_option("--iters", o->iters, "iterations per depth")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--lr", o->lr, "Adam learning rate")->capture_default_str();
               sub.add_option("--eikonal", o->eikonal, "Eikonal weight")->capture_default_str();
               sub.add_option("--up", o->up, "the target's axes: file (its mneu comment, else the source's), z, or y "
                              "(y-up tools, e.g. Blender's OBJ export)")->capture_default_str()->check(CLI::IsMember({"file", "z", "y"}));
               sub.add_option("--space", o->space, "the target's coordinates: file (its mneu comment, else the source's), "
                              "world (the model's scale_mat) or neus")->capture_default_str()->check(CLI::IsMember({"file", "world", "neus"}));
               sub.add_option("--preserve-clearance", o->preserve_clearance, "--preserve holds only surface farther than this "
                              "from every changed vertex (NeuS units)")->capture_default_str();
               o->preserve_opt = sub.add_option("--preserve", o->preserve, "weight holding the SDF network's output (sdf, features) at the "
                              "unedited surface to the source model's, so its colours stay (0: the paper's loss)")->capture_default_str();
               o->refresh_opt = sub.add_option("--refresh-every", o->refresh_every, "evaluate every octree node every N steps, between them "
                              "only nodes near the surface and the target (1: every node every step)")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--octree-k", o->k, "a cell with at least K surface samples splits")->capture_default_str();
               sub.add_option("--octree-band", o->band, "rings of cells around the surface at each depth")->capture_default_str();
               sub.add_option("--max-nodes", o->max_nodes, "octree node budget per depth: the edited region keeps the full "
                              "depth, the rest of the surface is refined less until the tree fits (0: none)")
                   ->capture_default_str()->check(CLI::NonNegativeNumber);
               sub.add_option("--metrics", o->metrics, "write metrics as JSON here (Chamfer, colour errors, preservation PSNR)");
               sub.add_option("--metrics-views", o->metrics_views, "preservation: views on a sphere of radius 2.5")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--metrics-size", o->metrics_size, "preservation: image width = height")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--metrics-margin", o->metrics_margin, "preservation: rays closer than this to the edit are left out (NeuS units)")->capture_default_str();
               sub.add_option("--color-tol", o->color_tol, "a target vertex whose colour differs from the source's by more "
                              "than this in some channel is painted (0.01 for subtle or global recolours)")->capture_default_str()
                   ->check(CLI::NonNegativeNumber);
               o->loss_opt = sub.add_option("--color-loss", o->color_loss, "colour: L2 per (vertex, camera) pair (pair) or "
                              "on vertex colours, the mean of a vertex's pairs (vertex, the paper's)")
                   ->capture_default_str()->check(CLI::IsMember({"pair", "vertex"}));
               o->targets_opt = sub.add_option("--unpainted-targets", o->unpainted_targets, "colour: unpainted vertices are "
                              "held to the model's own renders (render) or to their vertex colours (vertex, the paper's)")
                   ->capture_default_str()->check(CLI::IsMember({"render", "vertex"}));
               sub.add_flag("--paper", o->paper, "the paper's choices: --preserve 0 --refresh-every 1 --color-loss vertex "
                            "--unpainted-targets vertex (options given as well win)");
               sub.add_flag("--strict", o->strict, "an edited vertex outside the unit sphere of a model with a background "
                            "NeRF (where renders cannot show it) is an error, not a warning");
               sub.add_flag("--force", o->force, "overwrite existing outputs");
               return [o, &g] { return run(*o, g); };
             });

}  // namespace edit_cmd
}  // namespace mneu::cli
