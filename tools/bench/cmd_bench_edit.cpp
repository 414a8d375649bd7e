// mneu bench edit: the editing pipeline's figures, never run as a test.
//  1. Per octree depth (7, 8, 9 by default) on the reference 8 x 256 network (geometric init): time per
//     geometry-edit iteration (octree nodes evaluated, marching tets, Chamfer, backward, Eikonal, Adam)
//     and the peak RSS after that depth (peak of the process so far: depths run coarse to fine); and the
//     colour edit's time per iteration on the frozen-density cache and the cache's build time.
//  2. The four scripted edits (optim/scripted_edits.hpp) end to end on a model of the built-in scene
//     (--model, default tests/data/models/scene_small.safetensors; `--model reference` fits the
//     reference architecture to the scene first, optim/fit_scene.hpp, and --save-model keeps it):
//     source mesh extracted at --res with colours from --views sphere cameras, written to PLY and read
//     back, each edited target likewise (as a user's files would be); add / remove / deform run the
//     geometry edit at --octree-depths, paint the colour edit; reports Chamfer before/after (and the cut),
//     painted colour error before/after, preservation PSNR, and wall time.
#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <optional>

#include <unistd.h>

#include <nlohmann/json.hpp>

#include <mneu/core/sysinfo.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/optim/edit.hpp>
#include <mneu/optim/fit_scene.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/scripted_edits.hpp>
#include "../cli/common.hpp"
#include "../cli/options.hpp"

namespace mneu::cli {
namespace bench_edit_cmd {  // named: the CLI is a unity build

struct Opts {
  std::string model, save_model;
  long fit_sdf_iters = optim::FitSceneOptions{}.sdf_iters, fit_color_iters = optim::FitSceneOptions{}.color_iters;
  double fit_inv_s = optim::FitSceneOptions{}.inv_s;
  std::vector<int> depths{7, 8, 9};
  int depth_iters = 12;    // timed iterations per depth on the reference network (> refresh_every)
  int iters = 100;         // geometry iterations per depth for the scripted edits
  int color_iters = 1000;  // colour iterations for the paint edit
  double lr = optim::GeometryEditOptions{}.lr;
  // The per-depth timing edits the reference network at its geometric initialisation (or --timing-model),
  // at the edit's own learning rate unless --timing-lr (the step control lowers it where it diverges).
  double timing_lr = optim::GeometryEditOptions{}.lr;
  std::string timing_model;
  int refresh_every = optim::GeometryEditOptions{}.refresh_every;
  bool per_node = optim::GeometryEditOptions{}.node_schedule_per_node;
  std::int64_t backprop_nodes = optim::GeometryEditOptions{}.backprop_nodes;
  int fast_importance = RenderOptions{}.fast_importance;  // the colour edit's renders and cache
  std::vector<std::string> only;  // scripted edits to run (empty: all four)
  int res = 96, views = 32;
  int metrics_views = 6, metrics_size = 64;
  bool skip_reference = false, skip_edits = false, json = false, paper = false;
};

double mb(std::uint64_t b) { return double(b) / 1048576.0; }

nlohmann::json bench_reference(const Opts& o, const Globals& g) {
  nlohmann::json out = nlohmann::json::array();
  const NeusModel model = o.timing_model.empty() ? NeusModel(ModelConfig::neus(), g.seed + 1) : load_model(o.timing_model);
  const Mesh source = grid_surface(model, 64);
  // Target: the source deformed (the top pulled up), a typical local edit.
  optim::ScriptedEditOptions so;
  so.body_centre = Eigen::Vector3d::Zero();
  so.body_radius = source.V.rowwise().norm().maxCoeff();
  const auto e = optim::make_scripted_edit(source, optim::ScriptedEditKind::Deform, so);
  if (o.timing_model.empty())
    std::printf("reference network (SDF 8 x 256, colour 4 x 256, background NeRF), geometric init");
  else
    std::printf("%s", o.timing_model.c_str());
  std::printf("; source %lld vertices, deformed; lr %g\n", (long long)source.V.rows(), o.timing_lr);
  std::printf("each depth twice, side by side: every node every step (full) and incremental evaluation (a full pass at "
              "least every %d steps and when the measured motion needs one)\n", o.refresh_every);
  std::printf("%-6s %-12s %10s %10s %10s %7s %14s %8s %6s %16s %14s\n", "depth", "evaluation", "nodes", "s/iter", "evaluated",
              "full", "vertices/iter", "missed", "backs", "vertex Chamfer", "peak RSS MB");
  for (int d : o.depths) {
    double full_per = 0;
    for (const int refresh : {1, o.refresh_every}) {
      NeusModel m = model.clone();
      optim::GeometryEditOptions go;
      go.depths = {d};
      go.iters_per_depth = o.depth_iters;
      go.lr = o.timing_lr;
      go.refresh_every = refresh;
      go.node_schedule_per_node = o.per_node;
      go.backprop_nodes = o.backprop_nodes;
      go.seed = g.seed;
      std::vector<double> t;
      std::int64_t verts = 0;
      double last = now_seconds();
      const auto rep = optim::geometry_edit(m, source, e.target, go, [&](const optim::GeometryEditProgress& p) {
        const double now = now_seconds();
        t.push_back(now - last);
        last = now;
        verts = p.vertices;
        if (!p.event.empty()) std::printf("  %s\n", p.event.c_str());
      });
      // The first iteration's time includes the octree build and the Chamfer before: report the rest
      // (which include the incremental run's periodic full passes).
      double s = 0;
      for (std::size_t i = t.size() > 1 ? 1 : 0; i < t.size(); ++i) s += t[i];
      const double per = s / double(t.size() > 1 ? t.size() - 1 : 1);
      if (refresh == 1) full_per = per;
      const double frac = double(rep.nodes_evaluated) / double(std::max<std::int64_t>(rep.nodes_stepped, 1));
      std::printf("%-6d %-12s %10lld %10.2f %9.1f%% %7lld %14lld %8lld %6zu %16.4e %14.0f", d,
                  refresh == 1 ? "full" : "incremental", (long long)rep.nodes_per_depth[0], per, 100 * frac,
                  (long long)rep.full_passes, (long long)verts, (long long)rep.missed_sign_changes, rep.step_backs.size(),
                  rep.vertex_chamfer_after, mb(peak_rss_bytes()));
      if (refresh != 1) std::printf("   %.2fx faster", full_per / per);
      std::printf("\n");
      std::fflush(stdout);
      out.push_back({{"depth", d}, {"refresh_every", refresh}, {"octree_nodes", rep.nodes_per_depth[0]}, {"seconds_per_iter", per},
                     {"node_evaluations_fraction", frac}, {"missed_sign_changes", rep.missed_sign_changes},
                     {"full_passes", rep.full_passes}, {"step_backs", rep.step_backs.size()}, {"lr_final", rep.lr_final},
                     {"vertices", verts}, {"vertex_chamfer_after", rep.vertex_chamfer_after},
                     {"peak_rss_mb", mb(peak_rss_bytes())}});
    }
  }
  return out;
}

// The reference architecture without the background NeRF (the scene's background is constant), fitted
// to the built-in scene; saved to --save-model when given.
NeusModel fitted_reference(const Opts& o, const Globals& g) {
  ModelConfig cfg = ModelConfig::neus();
  cfg.nerf.enabled = false;
  NeusModel fitted(cfg, g.seed + 1);
  optim::FitSceneOptions fo;
  fo.sdf_iters = o.fit_sdf_iters;
  fo.color_iters = o.fit_color_iters;
  fo.inv_s = float(o.fit_inv_s);
  fo.seed = g.seed;
  const double tf = now_seconds();
  const auto fr = optim::fit_scene(fitted, ProceduralScene(), fo);
  std::printf("\nreference network (SDF 8 x 256, colour 4 x 256, no background) fitted to the built-in scene: %ld + %ld "
              "iterations, %.1f s; SDF error %.4f near the surface, %.4f in the cube; colour error %.4f; inv_s %g\n",
              fo.sdf_iters, fo.color_iters, now_seconds() - tf, fr.sdf_mae_near, fr.sdf_mae_uniform, fr.color_mae,
              double(fo.inv_s));
  if (!o.save_model.empty()) {
    save_model(fitted, o.save_model);
    std::printf("wrote %s\n", o.save_model.c_str());
  }
  std::fflush(stdout);
  return fitted;
}

nlohmann::json bench_edits(const Opts& o, const Globals& g) {
  const std::string path = o.model.empty() ? std::string("tests/data/models/scene_small.safetensors") : o.model;
  std::optional<NeusModel> fitted;
  if (path == "reference") {
    fitted.emplace(fitted_reference(o, g));
  } else if (!std::filesystem::exists(path)) {
    throw Error(path, "", "not found: pass --model (a model of the built-in scene, `mneu train builtin`, or `reference`)");
  }
  const NeusModel base = fitted ? std::move(*fitted) : load_model(path);
  const double t0 = now_seconds();
  // Meshes go through PLY files, as a user's would (mneu's writer, the reader Blender's files go through).
  const std::filesystem::path tmp = std::filesystem::temp_directory_path() / ("mneu-bench-edit-" + std::to_string(::getpid()));
  std::filesystem::create_directories(tmp);
  struct Cleanup {
    std::filesystem::path p;
    ~Cleanup() {
      std::error_code ec;
      std::filesystem::remove_all(p, ec);
    }
  } cleanup{tmp};
  auto through_ply = [&](const Mesh& m, const std::string& name) {
    const std::string f = (tmp / name).string();
    write_ply(f, m);
    return read_ply(f);
  };
  Mesh src = grid_surface(base, o.res);
  const auto cams = sphere_cameras(o.views, 2.5, 256, 256, 0.9);
  src.C = colour_extraction(base, src.V, vertex_normals(src), cams).C;
  src = through_ply(src, "source.ply");
  std::printf("\nscripted edits on %s: source %lld vertices (grid %d, colours from %d views, %.1f s)\n", path.c_str(),
              (long long)src.V.rows(), o.res, o.views, now_seconds() - t0);
  optim::PreservationOptions po;
  po.views = o.metrics_views;
  po.width = po.height = o.metrics_size;
  nlohmann::json out = nlohmann::json::array();
  for (auto kind : optim::kAllScriptedEdits) {
    if (!o.only.empty() && std::find(o.only.begin(), o.only.end(), optim::to_string(kind)) == o.only.end()) continue;
    auto e = optim::make_scripted_edit(src, kind);
    e.target = through_ply(e.target, std::string("edit_") + optim::to_string(kind) + ".ply");
    std::printf("%s\n", e.description.c_str());
    NeusModel model = base.clone();
    optim::EditOptions eo;
    eo.mode = e.geometry ? optim::EditMode::Geometry : optim::EditMode::Colour;
    eo.painted = e.painted;
    eo.region = e.region;
    eo.geometry.depths = o.depths;
    eo.geometry.iters_per_depth = o.iters;
    eo.geometry.lr = o.lr;
    eo.geometry.node_schedule_per_node = o.per_node;
    eo.geometry.backprop_nodes = o.backprop_nodes;
    eo.geometry.seed = g.seed;
    eo.colour.iters = o.color_iters;
    eo.colour.seed = g.seed;
    eo.colour.render.fast_importance = o.fast_importance;
    eo.cameras = cams;
    eo.preservation = po;
    if (o.paper) optim::paper_choices(eo);
    optim::EditCallbacks cb;
    cb.geometry = [](const optim::GeometryEditProgress& p) {
      if (!p.event.empty()) std::printf("  %s\n", p.event.c_str());
    };
    const optim::EditReport rep = optim::edit(model, src, e.target, eo, cb);
    nlohmann::json j = rep.to_json(true);
    j["name"] = optim::to_string(kind);
    j["description"] = e.description;
    if (rep.geometry) {
      const auto& r = *rep.geometry;
      std::printf("  surface Chamfer %.4e -> %.4e (%.1fx cut); vertex Chamfer %.4e -> %.4e; %.1f%% of node evaluations, "
                  "%lld full passes, %lld missed sign changes, %zu step backs (lr %.3g at the end); %.1f s\n",
                  r.chamfer_before, r.chamfer_after, j["chamfer_ratio"].get<double>(), r.vertex_chamfer_before,
                  r.vertex_chamfer_after, 100 * j["node_evaluations_fraction"].get<double>(), (long long)r.full_passes,
                  (long long)r.missed_sign_changes, r.step_backs.size(), r.lr_final, rep.seconds_geometry);
    }
    if (rep.colour) {
      const auto& r = *rep.colour;
      std::printf("  painted error %.4f -> %.4f (per pair %.4f -> %.4f), unpainted %.4f -> %.4f; %lld pairs, cache %lld of "
                  "%lld samples, %.1f s cache, %.1f ms/iter; %.1f s\n",
                  r.painted_error_before, r.painted_error_after, r.painted_pair_error_before, r.painted_pair_error_after,
                  r.unpainted_error_before, r.unpainted_error_after, (long long)r.pairs, (long long)r.cached_samples,
                  (long long)r.total_samples, r.seconds_cache, r.seconds_per_iter * 1e3, rep.seconds_colour);
    }
    const auto& pr = *rep.preservation;
    std::printf("  preservation PSNR %.2f dB (%lld of %lld pixels, %d views %dx%d), on the object's pixels %.2f dB (%lld)\n",
                pr.psnr, (long long)pr.pixels_kept, (long long)pr.pixels_total, pr.views, pr.width, pr.height,
                pr.object_psnr, (long long)pr.object_pixels_kept);
    std::fflush(stdout);
    out.push_back(j);
  }
  return out;
}

int bench_edit(const Opts& o, const Globals& g) {
  if (!o.save_model.empty() && o.model != "reference")
    throw UsageError("--save-model saves the fitted model of --model reference; --model is " +
                     (o.model.empty() ? std::string("not given") : "'" + o.model + "'"));
  nlohmann::json j;
  // The fitted model alone (--skip-edits --save-model): the scripted edits would fit it otherwise.
  if (o.skip_edits && o.model == "reference" && !o.save_model.empty()) fitted_reference(o, g);
  if (!o.skip_reference) j["reference_depths"] = bench_reference(o, g);
  if (!o.skip_edits) j["scripted_edits"] = bench_edits(o, g);
  j["peak_rss_mb"] = mb(peak_rss_bytes());
  if (o.json) std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

void declare(CLI::App& sub, Opts& o) {
  opt(sub, "--model", o.model, "a model of the built-in scene (default tests/data/models/scene_small.safetensors), or "
      "`reference`: fit the reference architecture to the scene first");
  opt(sub, "--save-model", o.save_model, "with --model reference: save the fitted model here");
  opt(sub, "--fit-sdf-iters", o.fit_sdf_iters, "with --model reference: SDF fitting iterations").min(0);
  opt(sub, "--fit-color-iters", o.fit_color_iters, "with --model reference: colour fitting iterations").min(0);
  opt(sub, "--fit-inv-s", o.fit_inv_s,
      "with --model reference: the fitted model's inv_s (e.g. 150 with short fits: a young network)").min(1e-3);
  opt(sub, "--octree-depths", o.depths, "octree depths, coarse to fine").list().range(1, 12);
  opt(sub, "--depth-iters", o.depth_iters, "timed iterations per depth (reference network)").min(1);
  opt(sub, "--iters-per-depth", o.iters, "geometry iterations per depth (scripted edits)").min(1);
  opt(sub, "--color-iters", o.color_iters, "colour iterations (paint)").min(0);
  opt(sub, "--lr", o.lr, "geometry edits' Adam learning rate (scripted edits)").above(0);
  opt(sub, "--timing-lr", o.timing_lr, "Adam learning rate of the per-depth timing (reference network at its "
      "initialisation, where 1e-3 diverges)").above(0);
  opt(sub, "--timing-model", o.timing_model, "time this model instead of the reference network at its initialisation");
  opt(sub, "--refresh-every", o.refresh_every, "the incremental run's longest interval between full passes").min(1);
  opt_enum(sub, "--node-schedule", o.per_node, {{"band", false}, {"per-node", true}},
           "incremental evaluation between full passes (mneu edit --node-schedule), timing and scripted edits");
  opt(sub, "--backprop-nodes", o.backprop_nodes, "a step's backward on this many sampled crossing-edge nodes (mneu edit "
      "--backprop-nodes; 0: all, exact), timing and scripted edits").min(0);
  opt(sub, "--fast-importance", o.fast_importance, "the colour edit's up-sampled samples on rays whose grid render they "
      "do not change (mneu edit --fast-importance; 0: NeuS's 64 on every ray)").min(0);
  opt(sub, "--only", o.only, "scripted edits to run (default all)").list()
      .choices({{"add"}, {"remove"}, {"deform"}, {"paint"}});
  opt(sub, "--res", o.res, "source mesh grid resolution").range(2, 4096);
  opt(sub, "--views", o.views, "cameras for colours").min(1);
  opt(sub, "--metrics-views", o.metrics_views, "preservation views").min(1);
  opt(sub, "--metrics-size", o.metrics_size, "preservation image size").min(1);
  flag(sub, "--skip-reference", o.skip_reference, "skip the per-depth timing");
  flag(sub, "--skip-edits", o.skip_edits, "skip the scripted edits");
  flag(sub, "--json", o.json, "also print JSON");
  flag(sub, "--paper", o.paper, "the scripted edits with the paper's choices (mneu edit --paper)");
  examples(sub, {"mneu bench edit --skip-reference --octree-depths 6,7 --iters-per-depth 40",
                 "mneu bench edit --skip-reference --only paint --paper",
                 "mneu bench edit --model reference --fit-sdf-iters 150 --fit-color-iters 60 --fit-inv-s 150 "
                 "--save-model young.safetensors --skip-reference --skip-edits"});
}

RegisterBench reg("edit", "editing: time per iteration and peak RSS per octree depth (reference network); the four scripted edits end to end",
                  [](CLI::App& sub, Globals& g) -> Runner {
                    auto o = std::make_shared<Opts>();
                    declare(sub, *o);
                    return [o, &g] { return bench_edit(*o, g); };
                  });

}  // namespace bench_edit_cmd
}  // namespace mneu::cli
