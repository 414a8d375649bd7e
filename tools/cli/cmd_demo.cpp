// mneu demo: the whole method on the built-in procedural scene, no download.
//
//   1. the scene's images from its exact renderer (DIR/scene/),
//   2. a NeuS model of it: the shipped small-preset model (tests/data/models/scene_small.safetensors, made by
//      the `mneu train builtin` command in the README), or --model M, or --train (trains one here),
//   3. its coloured mesh by marching tetrahedra and volume-rendered vertex colours (DIR/source.ply),
//   4. four scripted edits (optim/scripted_edits.hpp: add, remove, deform, paint), each propagated into
//      a copy of the model (geometry: Chamfer + Eikonal on octrees, SDF only; paint: colour network only),
//   5. renders of the same view before and after each edit, a contact sheet (DIR/summary.png: rows =
//      edits, columns = source mesh, edited mesh, render before, render after) and DIR/metrics.json.
// Each edit's view looks at the edited region from 2.5 units away. Sizes are the demo's, chosen to finish
// in minutes on 2 cores; `mneu edit` runs the paper's defaults.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>

#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/extract/raster.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/mesh/topology.hpp>
#include <mneu/optim/colour_edit.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/metrics.hpp>
#include <mneu/optim/scripted_edits.hpp>
#include <mneu/optim/train.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "render_util.hpp"
#include "sheet.hpp"
#include "train_util.hpp"

#ifndef MNEU_DEMO_MODEL
#define MNEU_DEMO_MODEL ""
#endif

namespace mneu::cli {
namespace demo_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;

struct Opts {
  std::string out = "mneu-demo";
  ModelArg model;  // --model: instead of the shipped one
  bool train = false, force = false;
  long train_iters = 8000;   // with train_lr: the recipe of the shipped model (tests/data/models/README.md)
  double train_lr = 4e-3;
  int res = 64, size = 128, views = 8;
  std::vector<int> depths{6, 7};
  int iters = 160, color_iters = 1000;
  double color_lr = 3e-3;  // above the paper's 1e-3 (`mneu edit`'s default) to converge in the demo's budget
};

Image8 render_view(const NeusModel& m, const Camera& cam) {
  const RayBatch rb = camera_rays(cam);
  Tensorf rays = rb;
  return to_png(render_rays(m, rays, RenderOptions{}).rgb, cam.width, cam.height);
}

// A camera 2.5 from the origin looking at the region's centroid, from the side the region faces.
Camera view_of(const Tensorf& region, int size) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < region.rows(); ++i) c += region.row(i).cast<double>().transpose();
  if (region.rows() > 0) c /= double(region.rows());
  Eigen::Vector3d d = c.norm() > 1e-6 ? c.normalized() : Eigen::Vector3d(1, 0, 0);
  d = (d + Eigen::Vector3d(0, 0, 0.35)).normalized();  // a little from above, as one looks at a table
  return look_at(2.5 * d, c, Eigen::Vector3d::UnitZ(), size, size, 0.9);
}

Mesh extract_coloured(const NeusModel& model, int res, int views, int cam_size) {
  const RegularGrid grid = make_grid(res, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const std::vector<float> values = evaluate_grid_banded(model, grid, 4, 1.5f, nullptr);
  const MarchingTetsResult r = marching_tets(grid, values.data(), 0.f);
  if (r.F.rows() == 0) throw Error("demo model", "", "its SDF has no surface inside [-1,1]^3");
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  const ColourExtraction ce =
      colour_extraction(model, m.V, vertex_normals(m), sphere_cameras(views, 2.5, cam_size, cam_size, 0.9), {});
  m.C = ce.C;
  m.scalars.push_back({"views", ce.views});
  m.comments.push_back("mneu demo: marching tetrahedra, res " + std::to_string(res));
  return m;
}

void write_mesh_neus(const std::string& path, Mesh m, const Eigen::Matrix4d& S) {
  transform_mesh(m, S);
  tag_space(m, "world", S);
  write_mesh(path, m);
}

// The model the demo starts from: --model, else the shipped one (unless --train); null: none, train one.
std::unique_ptr<NeusModel> given_model(const Opts& o, const Globals& g, std::string& from) {
  const std::string shipped = demo_model_path();  // installed: share/mneu beside the binary's prefix
  from = !o.model.path.empty() ? o.model.path : o.train ? "" : shipped;
  if (!o.model.path.empty()) return std::make_unique<NeusModel>(o.model.load(g));
  if (!from.empty()) return std::make_unique<NeusModel>(load_model(from));
  if (!o.train && !g.quiet)
    std::printf("shipped model %s not found: training one (8000 iterations, about 15 minutes on 2 cores; --model M to "
                "use another)\n", MNEU_DEMO_MODEL_FILE);
  return nullptr;
}

// A small-preset model trained on the built-in scene as `mneu train builtin` trains it, saved to `file`.
std::unique_ptr<NeusModel> trained_model(const Opts& o, const Globals& g, const std::string& file) {
  TrainSettings ts;  // `mneu train builtin`'s defaults
  ts.iters = o.train_iters;
  ts.lr = o.train_lr;
  const Dataset ds = builtin_dataset(ts, g.seed);
  ModelConfig cfg = ModelConfig::small();
  cfg.scale_mat = ds.scale_mat;
  auto model = std::make_unique<NeusModel>(cfg, g.seed);
  const optim::TrainOptions to = train_options(ts, g.seed);
  Progress pr("train", to.iters, g.quiet);
  optim::train(*model, ds, to, [&](const optim::TrainProgress& p) {
    char d[96];
    std::snprintf(d, sizeof d, "loss %.4f psnr %.2f", p.loss, p.psnr);
    pr.update(p.iter, d);
  });
  pr.done();
  save_model(*model, file);
  return model;
}

int run(const Opts& o, const Globals& g) {
  const double t_start = now_seconds();
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // each step's line shows as it finishes, also in a log file
  // The model is read and the folder checked before anything is written.
  std::string model_from;
  std::unique_ptr<NeusModel> model = given_model(o, g, model_from);
  Outputs outs({o.model.path, o.model.scale_mat}, o.force);
  outs.folder(o.out);
  std::error_code ec;
  if (fs::exists(fs::path(o.out) / "summary.png", ec) && !o.force)
    throw Error(o.out, "", "already holds a demo (summary.png); pass --force to overwrite it or -o another folder");
  outs.create_folders();
  fs::create_directories(fs::path(o.out) / "scene", ec);
  if (ec) throw Error(o.out, "", "cannot create the output folder: " + ec.message());
  const std::string dir = o.out;
  auto path = [&](const std::string& f) { return (fs::path(dir) / f).string(); };
  // The output folder is the run's record too: config.json (resolved options) and log.txt.
  if (g.run_dir.empty() && g.record_run) g.record_run(dir);
  nlohmann::json metrics;

  // 1. The scene's images (exact renderer).
  const ProceduralScene scene;
  {
    const Dataset ds = make_scene_dataset(scene, 4, o.size, o.size, g.seed + 1, SceneDatasetOptions{});
    for (std::size_t i = 0; i < ds.images.size(); ++i) write_png(path("scene/view_" + std::to_string(i) + ".png"), ds.images[i]);
    if (!g.quiet) std::printf("[1/5] scene: %zu exact renders in %s/scene/\n", ds.images.size(), dir.c_str());
  }

  // 2. The model.
  if (!model) {
    model = trained_model(o, g, path("model.safetensors"));
    model_from = path("model.safetensors");
  }
  const Eigen::Matrix4d S = model->config().scale_mat;
  metrics["model"] = model_from;
  if (!g.quiet) std::printf("[2/5] model: %s\n", model_from.c_str());

  // 3. The coloured mesh.
  double t0 = now_seconds();
  const Mesh source = extract_coloured(*model, o.res, o.views, o.size);
  write_mesh_neus(path("source.ply"), source, S);
  const TopologyReport topo = topology_report(source.V, source.F);
  metrics["source_mesh"] = {{"vertices", source.V.rows()}, {"faces", source.F.rows()}, {"watertight", topo.watertight},
                            {"euler", topo.euler}, {"seconds", now_seconds() - t0}};
  if (!g.quiet)
    std::printf("[3/5] coloured mesh: %lld vertices, %lld faces, watertight %s (%.1f s) -> %s\n",
                (long long)source.V.rows(), (long long)source.F.rows(), topo.watertight ? "yes" : "no",
                now_seconds() - t0, path("source.ply").c_str());

  // 4. Four edits.
  std::vector<std::vector<Image8>> rows;
  std::vector<std::string> labels;
  nlohmann::json edits = nlohmann::json::array();
  int k = 0;
  for (const optim::ScriptedEditKind kind : optim::kAllScriptedEdits) {
    ++k;
    t0 = now_seconds();
    const optim::ScriptedEdit se = optim::make_scripted_edit(source, kind);
    const std::string name = optim::to_string(kind);
    write_mesh_neus(path("edit_" + name + ".ply"), se.target, S);
    NeusModel edited = model->clone();
    nlohmann::json e{{"edit", name}, {"description", se.description}};
    if (se.geometry) {
      optim::GeometryEditOptions eo;
      eo.depths = o.depths;
      eo.iters_per_depth = o.iters;
      eo.seed = g.seed;
      Progress pr("[4/5] " + name, long(o.depths.size()) * o.iters, g.quiet);
      const auto rep = optim::geometry_edit(edited, source, se.target, eo, [&](const optim::GeometryEditProgress& p) {
        char d[96];
        std::snprintf(d, sizeof d, "depth %d chamfer %.2e", p.depth, p.chamfer);
        pr.update(p.iter, d);
      });
      pr.done();
      e["chamfer_before"] = rep.chamfer_before;
      e["chamfer_after"] = rep.chamfer_after;
      e["chamfer_ratio"] = rep.chamfer_before / std::max(rep.chamfer_after, 1e-30);
      e["vertex_chamfer_before"] = rep.vertex_chamfer_before;
      e["vertex_chamfer_after"] = rep.vertex_chamfer_after;
      e["depths"] = o.depths;
      e["iters_per_depth"] = o.iters;
    } else {
      optim::ColourEditOptions co;
      co.iters = o.color_iters;
      co.lr = o.color_lr;
      co.seed = g.seed;
      Progress pr("[4/5] " + name, o.color_iters, g.quiet);
      const auto rep = optim::colour_edit(edited, se.target, se.painted, sphere_cameras(o.views, 2.5, o.size, o.size, 0.9),
                                          co, [&](const optim::ColourEditProgress& p) {
                                            char d[64];
                                            std::snprintf(d, sizeof d, "loss %.2e", p.loss);
                                            pr.update(p.iter, d);
                                          });
      pr.done();
      e["painted_error_before"] = rep.painted_error_before;
      e["painted_error_after"] = rep.painted_error_after;
      e["unpainted_error_before"] = rep.unpainted_error_before;
      e["unpainted_error_after"] = rep.unpainted_error_after;
      e["color_iters"] = o.color_iters;
      e["color_lr"] = o.color_lr;
      e["visible_pairs"] = rep.pairs;
      e["supervised_pairs"] = rep.supervised_pairs;
      e["cameras"] = rep.cameras;
    }
    save_model(edited, path("edit_" + name + ".safetensors"));
    optim::PreservationOptions po;
    const optim::PreservationReport pres = optim::preservation_psnr(*model, edited, se.region, po);
    e["preservation_psnr"] = pres.psnr;
    e["preservation_object_psnr"] = pres.object_psnr;
    e["preservation"] = {{"views", pres.views},         {"width", pres.width},
                         {"height", pres.height},       {"margin", pres.margin},
                         {"pixels_kept", pres.pixels_kept}, {"pixels_total", pres.pixels_total},
                         {"object_pixels_kept", pres.object_pixels_kept}};
    // The same view before and after, and the two meshes from it.
    const Camera cam = view_of(se.region, o.size);
    const Image8 before = render_view(*model, cam), after = render_view(edited, cam);
    write_png(path("render_" + name + "_before.png"), before);
    write_png(path("render_" + name + "_after.png"), after);
    rows.push_back({rasterize_mesh(source, cam), rasterize_mesh(se.target, cam), before, after});
    labels.push_back(name);
    e["seconds"] = now_seconds() - t0;
    if (!g.quiet) {
      std::printf("[4/5] %d/4 %s: %s\n      ", k, name.c_str(), se.description.c_str());
      if (se.geometry)
        std::printf("surface Chamfer %.3e -> %.3e (%.1fx)", e["chamfer_before"].get<double>(),
                    e["chamfer_after"].get<double>(), e["chamfer_ratio"].get<double>());
      else
        std::printf("painted colour error %.3f -> %.3f (unpainted vertices %.3f -> %.3f)",
                    e["painted_error_before"].get<double>(), e["painted_error_after"].get<double>(),
                    e["unpainted_error_before"].get<double>(), e["unpainted_error_after"].get<double>());
      std::printf(", unedited region %.1f dB (its object pixels %.1f dB), %.0f s\n", pres.psnr, pres.object_psnr,
                  e["seconds"].get<double>());
    }
    edits.push_back(e);
  }
  metrics["edits"] = edits;

  // 5. Summary.
  const Image8 sheet = contact_sheet(rows, labels, {"source mesh", "edited mesh", "before", "after"}, o.size, o.size);
  write_png(path("summary.png"), sheet);
  metrics["seconds"] = now_seconds() - t_start;
  metrics["peak_rss_mb"] = double(peak_rss_bytes()) / 1048576.0;
  metrics["threads"] = g.threads;
  metrics["seed"] = g.seed;
  write_file_atomic(path("metrics.json"), metrics.dump(2) + "\n");
  std::printf("[5/5] done in %.0f s: %s (rows: add, remove, deform, paint; columns: source mesh, edited mesh, "
              "render before, render after) and %s\n",
              now_seconds() - t_start, path("summary.png").c_str(), path("metrics.json").c_str());
  return 0;
}

void declare(CLI::App& sub, Opts& o) {
  opt(sub, "-o,--output", o.out, "output folder");
  flag(sub, "--force", o.force, "overwrite a previous demo in the output folder");
  const std::string m = "Model";
  bind_model(sub, o.model, "--model", false);
  flag(sub, "--train", o.train, "train the model here instead of loading the shipped one").group(m);
  opt(sub, "--train-iters", o.train_iters, "iterations for --train").min(1).group(m);
  opt(sub, "--train-lr", o.train_lr, "learning rate for --train").above(0).group(m);
  const std::string e = "Edits";
  opt(sub, "--res", o.res, "marching-tetrahedra grid resolution of the source mesh").range(2, 4096).group(e);
  opt(sub, "--views", o.views, "cameras for vertex colours and colour editing").min(1).group(e);
  opt(sub, "--octree-depths", o.depths, "octree depths of the geometry edits, coarse to fine").list().range(1, 12).group(e);
  opt(sub, "--iters-per-depth", o.iters, "geometry-edit Adam steps at each octree depth").min(1).group(e);
  opt(sub, "--color-iters", o.color_iters, "colour-edit iterations").min(0).group(e);
  opt(sub, "--color-lr", o.color_lr, "colour-edit Adam learning rate (mneu edit: 1e-3, the paper's)").above(0).group(e);
  opt(sub, "--size", o.size, "render and tile size (pixels)").min(8).group(e);
  examples(sub, {"mneu demo -o mneu-demo",
                 "mneu demo -o quick --octree-depths 5,6 --iters-per-depth 40 --color-iters 200",
                 "mneu demo -o paper --octree-depths 7,8,9 --iters-per-depth 100",
                 "mneu demo --train -o trained"});
}

Register reg("demo", "the whole method on the built-in scene: model, coloured mesh, four edits, renders, summary",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               declare(sub, *o);
               return [o, &g]() { return run(*o, g); };
             });

}  // namespace demo_cmd
}  // namespace mneu::cli
