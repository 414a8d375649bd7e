// mneu demo: the whole method on the built-in procedural scene, no download.
//
//   1. the scene's images from its exact renderer (DIR/scene/),
//   2. a NeuS model of it: the shipped small-preset model (tests/data/models/scene_small.safetensors, made by
//      the `mneu train builtin` command in the README), or --model M, or --train (trains one here),
//   3. its coloured mesh by marching tetrahedra and volume-rendered vertex colours (DIR/source.ply),
//   4. four scripted edits (optim/scripted_edits.hpp: add, remove, deform, paint), each propagated into
//      a copy of the model (geometry: Chamfer + Eikonal on octrees, SDF only; paint: colour network only),
//      and the added sphere with its colour (add_paint: geometry, then colour on the edited field's mesh),
//   5. renders of the same view before and after each edit, a contact sheet (DIR/summary.png: rows =
//      edits, columns = source mesh, edited mesh, render before, render after) and DIR/metrics.json.
// Each edit's view looks at the object from the side of its edited region, 2.5 units away, with a field
// of view that the object fills (256 x 256, RenderOptions' default sampler: the accelerated one). Sizes are the demo's, chosen to finish
// in minutes on 2 cores; `mneu edit` runs the paper's defaults.
#include <algorithm>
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
#include <mneu/optim/edit.hpp>
#include <mneu/optim/scripted_edits.hpp>
#include <mneu/optim/train.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "render_util.hpp"
#include "sheet.hpp"
#include "train_util.hpp"
#include "view_report.hpp"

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
  int res = 64, size = 256, views = 8, camera_size = 128;
  std::vector<int> depths{6, 7};
  int iters = 160, color_iters = 1000;
  double color_lr = 3e-3;  // above the paper's 1e-3 (`mneu edit`'s default) to converge in the demo's budget
  bool paper = false;
};

Image8 render_view(const NeusModel& m, const Camera& cam) {
  const RayBatch rb = camera_rays(cam);
  Tensorf rays = rb;
  return to_png(render_rays(m, rays, RenderOptions{}).rgb, cam.width, cam.height);
}

// A camera 2.5 from the centre of both meshes' box, on the side the edited region faces (a little from
// above, as one looks at a table), its field of view just wide enough for every vertex of both meshes:
// the object fills the frame.
Camera view_of(const Tensorf& region, const Mesh& source, const Mesh& target, int size) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (Eigen::Index i = 0; i < region.rows(); ++i) c += region.row(i).cast<double>().transpose();
  if (region.rows() > 0) c /= double(region.rows());
  const Eigen::Vector3d lo = source.V.colwise().minCoeff().cwiseMin(target.V.colwise().minCoeff()).cast<double>().transpose();
  const Eigen::Vector3d hi = source.V.colwise().maxCoeff().cwiseMax(target.V.colwise().maxCoeff()).cast<double>().transpose();
  const Eigen::Vector3d centre = 0.5 * (lo + hi);
  Eigen::Vector3d d = (c - centre).norm() > 1e-6 ? (c - centre).normalized() : Eigen::Vector3d(1, 0, 0);
  d = (d + Eigen::Vector3d(0, 0, 0.35)).normalized();
  const Eigen::Vector3d eye = centre + 2.5 * d, f = -d;
  const Eigen::Vector3d right = f.cross(Eigen::Vector3d::UnitZ()).normalized(), up = right.cross(f);
  double t = 0;  // the largest tangent of a vertex's angle off the axis, horizontally or vertically
  for (const Mesh* m : {&source, &target})
    for (Eigen::Index i = 0; i < m->V.rows(); ++i) {
      const Eigen::Vector3d v = m->V.row(i).cast<double>().transpose() - eye;
      const double z = std::max(v.dot(f), 1e-3);
      t = std::max({t, std::abs(v.dot(right)) / z, std::abs(v.dot(up)) / z});
    }
  constexpr double kMargin = 1.06;
  return look_at(eye, centre, Eigen::Vector3d::UnitZ(), size, size, 2 * std::atan(kMargin * t));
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
  const Mesh source = extract_coloured(*model, o.res, o.views, o.camera_size);
  write_mesh_neus(path("source.ply"), source, S);
  const TopologyReport topo = topology_report(source.V, source.F);
  metrics["source_mesh"] = {{"vertices", source.V.rows()}, {"faces", source.F.rows()}, {"watertight", topo.watertight},
                            {"euler", topo.euler}, {"seconds", now_seconds() - t0}};
  if (!g.quiet)
    std::printf("[3/5] coloured mesh: %lld vertices, %lld faces, watertight %s (%.1f s) -> %s\n",
                (long long)source.V.rows(), (long long)source.F.rows(), topo.watertight ? "yes" : "no",
                now_seconds() - t0, path("source.ply").c_str());

  // 4. The edits: the four scripted ones, then the added sphere with its colour (add-then-paint: the
  //    geometry first, then the colours on the edited field's mesh).
  struct DemoEdit {
    optim::ScriptedEditKind kind;
    optim::EditMode mode;
    const char* name;
  };
  const DemoEdit demo_edits[] = {{optim::ScriptedEditKind::Add, optim::EditMode::Geometry, "add"},
                                 {optim::ScriptedEditKind::Remove, optim::EditMode::Geometry, "remove"},
                                 {optim::ScriptedEditKind::Deform, optim::EditMode::Geometry, "deform"},
                                 {optim::ScriptedEditKind::Paint, optim::EditMode::Colour, "paint"},
                                 {optim::ScriptedEditKind::Add, optim::EditMode::Both, "add_paint"}};
  const int n_edits = int(std::size(demo_edits));
  std::vector<std::vector<Image8>> rows;
  std::vector<std::string> labels;
  nlohmann::json edits = nlohmann::json::array();
  int k = 0;
  for (const DemoEdit& de : demo_edits) {
    ++k;
    t0 = now_seconds();
    const optim::ScriptedEdit se = optim::make_scripted_edit(source, de.kind);
    const std::string name = de.name;
    write_mesh_neus(path("edit_" + name + ".ply"), se.target, S);
    NeusModel edited = model->clone();
    optim::EditOptions eo;
    eo.mode = de.mode;
    eo.painted = se.painted;
    eo.region = se.region;
    eo.geometry.depths = o.depths;
    eo.geometry.iters_per_depth = o.iters;
    eo.geometry.seed = g.seed;
    eo.colour.iters = o.color_iters;
    eo.colour.lr = o.color_lr;
    eo.colour.seed = g.seed;
    if (o.paper) optim::paper_choices(eo);
    eo.cameras = sphere_cameras(o.views, 2.5, o.camera_size, o.camera_size, 0.9);
    Progress geo("[4/5] " + name + " geometry", long(o.depths.size()) * o.iters, g.quiet),
        col("[4/5] " + name + " colour", long(o.color_iters), g.quiet);
    optim::EditCallbacks cb;
    cb.geometry = [&](const optim::GeometryEditProgress& p) {
      char d[96];
      std::snprintf(d, sizeof d, "depth %d chamfer %.2e", p.depth, p.chamfer);
      if (!p.event.empty()) Progress::note(p.event);
      geo.update(p.iter, d);
    };
    cb.colour = [&](const optim::ColourEditProgress& p) {
      char d[64];
      std::snprintf(d, sizeof d, "loss %.2e", p.loss);
      col.update(p.iter, d);
    };
    cb.stage = [&](const std::string& stage, const optim::EditReport&) {
      edit_stage_lines(stage, geo, col);
    };
    cb.warning = [](const std::string& w) { Progress::note("warning: " + w); };
    const optim::EditReport rep = optim::edit(edited, source, se.target, eo, cb);
    save_model(edited, path("edit_" + name + ".safetensors"));
    nlohmann::json e = rep.to_json(true);
    e["name"] = name;
    e["description"] = se.description;
    // The same view before and after, and the two meshes from it.
    const Camera cam = view_of(se.region, source, se.target, o.size);
    const Image8 before = render_view(*model, cam), after = render_view(edited, cam);
    write_png(path("render_" + name + "_before.png"), before);
    write_png(path("render_" + name + "_after.png"), after);
    rows.push_back({rasterize_mesh(source, cam), rasterize_mesh(se.target, cam), before, after});
    labels.push_back(name);
    e["seconds"] = now_seconds() - t0;  // the edit, its metrics and the renders
    if (!g.quiet)
      std::printf("[4/5] %d/%d %s (%s): %s\n      %s, %.0f s\n", k, n_edits, name.c_str(), optim::to_string(de.mode),
                  se.description.c_str(), optim::edit_summary_line(e).c_str(), e["seconds"].get<double>());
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
  std::printf("[5/5] done in %.0f s: %s (rows: add, remove, deform, paint, add_paint; columns: source mesh, edited mesh, "
              "render before, render after) and %s\n",
              now_seconds() - t_start, path("summary.png").c_str(), path("metrics.json").c_str());
  view::write_demo_report(dir, g);  // DIR/index.html: the viewer with the meshes, renders and metrics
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
  opt(sub, "--camera-size", o.camera_size, "image size of the cameras for vertex colours and colour editing (pixels; "
      "which pixels a vertex projects to)").min(8).group(e);
  flag(sub, "--paper", o.paper, "the paper's choices in every edit (mneu edit --paper)").group(e);
  examples(sub, {"mneu demo -o mneu-demo",
                 "mneu demo -o quick --octree-depths 5,6 --iters-per-depth 40 --color-iters 200",
                 "mneu demo -o paper --octree-depths 7,8,9 --iters-per-depth 100 --paper",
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
