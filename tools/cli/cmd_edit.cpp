// mneu edit: propagate an edit of the extracted mesh back into the field: geometry (Chamfer + Eikonal on
// octree grids, SDF network only), then colour (painted vertex colours, colour network only, on the
// frozen-density cache). All checks of the inputs run before any optimisation; nothing is written unless
// every stage succeeds.
#include <algorithm>
#include <cstdio>
#include <optional>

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
#include "bind.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "view_report.hpp"

namespace mneu::cli {
namespace edit_cmd {  // named: the CLI is a unity build

struct Opts {
  ModelArg model;
  std::string target, source, out, mode = "geometry", metrics, dataset;
  int views = optim::kEditViews;
  // The library's defaults (the paper's depths 7, 8, 9 and 100 iterations); the options bind to its
  // fields, edit_options() fills in what the command line does not name (mode, seed, cameras).
  optim::EditOptions edit;
  std::string up = "file", space = "file";
  bool paper = false, force = false;
  // The options --paper sets, unless given (on the command line or in a config file).
  CLI::Option *preserve_opt = nullptr, *refresh_opt = nullptr, *loss_opt = nullptr, *targets_opt = nullptr,
              *depth_opt = nullptr;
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

// The library's options from the command line: --paper's choices under the options given as well, the
// seed, the colour stage's cameras (the dataset's, read before any work), the metrics.
optim::EditOptions edit_options(const Opts& o, const Globals& g, const std::optional<CameraSet>& ds) {
  optim::EditOptions eo = o.edit;
  eo.mode = optim::edit_mode(o.mode);
  if (o.paper) {
    const optim::EditOptions given = eo;
    optim::paper_choices(eo);
    if (o.preserve_opt->count()) eo.geometry.preserve_weight = given.geometry.preserve_weight;
    if (o.refresh_opt->count()) eo.geometry.refresh_every = given.geometry.refresh_every;
    if (o.loss_opt->count()) eo.colour.loss = given.colour.loss;
    if (o.targets_opt->count()) eo.colour.keep_unpainted_renders = given.colour.keep_unpainted_renders;
    if (o.depth_opt->count()) eo.colour_depth = given.colour_depth;
  }
  eo.geometry.seed = eo.colour.seed = g.seed;
  if (eo.mode != optim::EditMode::Geometry)
    eo.cameras = ds ? ds->cameras : optim::edit_sphere_cameras(o.views);
  eo.measure_preservation = !o.metrics.empty();
  eo.preservation.height = eo.preservation.width;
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
  check_fast_importance(o.edit.colour.render);
  Outputs outs({o.model.path, o.model.scale_mat, o.target, o.source, o.dataset}, o.force);
  outs.file(o.out, OutKind::Model);
  if (!o.metrics.empty()) outs.file(o.metrics, OutKind::Json, "--metrics");
  // Every input read before any work: the dataset's cameras (and scale_mat), the model, both meshes.
  std::optional<CameraSet> ds;
  if (!o.dataset.empty()) ds = read_cameras(o.dataset);
  NeusModel model = o.model.load(g, ds ? std::optional<Eigen::Matrix4d>(ds->scale_mat) : std::nullopt, o.dataset);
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
  const optim::EditOptions eo = edit_options(o, g, ds);
  outs.create_folders();
  Progress geo("geometry", long(eo.geometry.depths.size()) * eo.geometry.iters_per_depth, g.quiet),
      col("colour", eo.colour.iters, g.quiet);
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
    edit_stage_lines(stage, geo, col);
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
  view::write_edit_report(g, o.model.path, o.source, o.target, o.out, o.metrics);  // --run-dir: DIR/index.html
  return 0;
}

void declare(CLI::App& sub, Opts& o) {
  bind_model(sub, o.model);
  opt(sub, "--source", o.source, "the mesh before the edit (what mneu extract wrote)").required();
  opt(sub, "--target", o.target, "the edited mesh (.ply or .obj)").required();
  opt(sub, "-o,--output", o.out, "edited model to write (.safetensors)").required();
  opt(sub, "--mode", o.mode, "what the edit changes: geometry, color (vertex colours), or both (geometry, then colour)")
      .choices({{"geometry"}, {"color", {"colour"}}, {"both"}});
  flag(sub, "--paper", o.paper, "the paper's choices: --preserve 0 --refresh-every 1 --color-loss vertex "
       "--unpainted-targets vertex --color-depth (the finest of --octree-depths) (options given as well win)");
  flag(sub, "--strict", o.edit.strict, "an edited vertex outside the unit sphere of a model with a background NeRF "
       "(where renders cannot show it) is an error, not a warning");
  flag(sub, "--force", o.force, "overwrite existing outputs");
  bind_geometry_edit(sub, o.edit.geometry);
  o.preserve_opt = sub.get_option("--preserve");
  o.refresh_opt = sub.get_option("--refresh-every");
  const std::string c = "Colour";
  bind_colour_edit(sub, o.edit.colour, c);
  o.loss_opt = sub.get_option("--color-loss");
  o.targets_opt = sub.get_option("--unpainted-targets");
  bind_edit_match(sub, o.edit.match, c);
  opt(sub, "--color-depth", o.edit.colour_depth, "--mode color: also supervise the model's surface extracted on an "
      "octree refined to this depth at the painted vertices, coloured from the target (fine patterns on a coarse "
      "mesh; 0: the target's vertices only)").range(0, 16).group(c);
  o.depth_opt = sub.get_option("--color-depth");
  bind_edit_views(sub, o.views, c);
  opt(sub, "--dataset", o.dataset, "colour: this dataset's cameras instead (NeRF-synthetic train split, or NeuS/IDR); "
      "a .pth also takes its scale_mat from a NeuS/IDR folder").group(c);
  const std::string f = "The target's frame (a mesh saved without mneu's comments)";
  opt(sub, "--up", o.up, "the target's axes: file (its mneu comment, else the source's), z, or y (y-up tools, e.g. "
      "Blender's OBJ export)").choices({{"file"}, {"z"}, {"y"}}).group(f);
  opt(sub, "--space", o.space, "the target's coordinates: file (its mneu comment, else the source's), world (the "
      "model's scale_mat) or neus").choices({{"file"}, {"world"}, {"neus"}}).group(f);
  const std::string m = "Metrics";
  opt(sub, "--metrics", o.metrics, "write metrics as JSON here (Chamfer, colour errors, preservation PSNR)").group(m);
  opt(sub, "--metrics-views", o.edit.preservation.views, "preservation: views on a sphere of radius 2.5").min(1).group(m);
  opt(sub, "--metrics-size", o.edit.preservation.width, "preservation: image width = height").min(1).group(m);
  opt(sub, "--metrics-margin", o.edit.preservation.margin, "preservation: rays closer than this to the edit are left out "
      "(NeuS units)").min(0).group(m);
}

Register reg("edit", "propagate an edit of the mesh into the model (geometry: Chamfer + Eikonal on octree grids; colour: painted vertex colours)",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               declare(sub, *o);
               examples(sub, {"mneu edit model.safetensors --source source.ply --target edited.ply -o edited.safetensors",
                              "mneu edit model.safetensors --source source.ply --target painted.ply --mode color "
                              "--color-iters 300 --color-tol 0.01 -o painted.safetensors",
                              "mneu edit ckpt_300000.pth --scale-mat data/case --source source.ply --target edited.ply "
                              "--mode both --dataset data/case --metrics m.json -o edited.safetensors",
                              "mneu edit model.safetensors --source source.ply --target edited.ply --octree-depths 6,7 "
                              "--iters-per-depth 30 --max-nodes 200000 -o quick.safetensors",
                              "mneu edit model.safetensors --source source.ply --target painted.ply --mode both --paper "
                              "--color-loss pair --strict -o paper.safetensors"});
               return [o, &g] { return run(*o, g); };
             });

}  // namespace edit_cmd
}  // namespace mneu::cli
