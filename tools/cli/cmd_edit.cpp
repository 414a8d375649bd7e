// mneu edit: propagate an edit of the extracted mesh back into the field: geometry (Chamfer + Eikonal on
// octree grids, SDF network only), then colour (painted vertex colours, colour network only, on the
// frozen-density cache). All checks of the inputs run before any optimisation; nothing is written unless
// every stage succeeds.
#include <cmath>
#include <cstdio>
#include <optional>

#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/optim/colour_edit.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/metrics.hpp>
#include "common.hpp"
#include "bind.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"

namespace mneu::cli {
namespace edit_cmd {  // named: the CLI is a unity build

struct Opts {
  ModelArg model;
  std::string target, source, out, mode = "geometry", metrics, dataset;
  int views = 32;
  optim::GeometryEditOptions geo;      // the library's defaults (the paper's: depths 7, 8, 9; 100 iterations)
  optim::ColourEditOptions colour;
  optim::PreservationOptions preservation;
  std::string up = "file", space = "file";
  bool force = false;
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

int run(const Opts& o, const Globals& g) {
  Outputs outs({o.model.path, o.model.scale_mat, o.target, o.source, o.dataset}, o.force);
  outs.file(o.out, OutKind::Model);
  if (!o.metrics.empty()) outs.file(o.metrics, OutKind::Json, "--metrics");
  const bool geometry = o.mode != "color", colour = o.mode != "geometry";
  // Every input read before any work: the dataset (its cameras and scale_mat), the model, both meshes.
  std::optional<Dataset> ds;
  if (!o.dataset.empty()) ds = read_dataset(o.dataset);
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
  // the box, a colour edit without colours): Error, exit 1, nothing written.
  validate_mesh(source, o.source);
  validate_mesh(target, o.target);
  check_inside(target, o.target);
  if (colour && !target.has_colors())
    throw Error(o.target, "", "has no vertex colours: a colour edit (--mode " + o.mode + ") needs a painted mesh");
  const EditDiff diff = classify_edit(source, target);
  if (!g.quiet) std::printf("%s\n", diff.summary().c_str());
  if (diff.empty()) std::fprintf(stderr, "mneu: warning: no change detected between %s and %s\n", o.source.c_str(), o.target.c_str());
  if (geometry && diff.moved + diff.added + diff.removed == 0)
    std::fprintf(stderr, "mneu: warning: no geometry change detected; the geometry stage will only refit the surface\n");
  if (colour && diff.n_painted == 0) std::fprintf(stderr, "mneu: warning: no painted vertices detected\n");
  outs.create_folders();
  std::optional<NeusModel> before;
  if (!o.metrics.empty()) before = model.clone();
  nlohmann::json metrics{{"mode", o.mode}, {"edit", diff.summary()}};
  if (geometry) {
    optim::GeometryEditOptions eo = o.geo;
    eo.seed = g.seed;
    Progress pr("geometry", long(eo.depths.size()) * eo.iters_per_depth, g.quiet);
    const auto rep = optim::geometry_edit(model, source, target, eo, [&](const optim::GeometryEditProgress& p) {
      char d[160];
      std::snprintf(d, sizeof d, "depth %d chamfer %.3e eikonal %.3f preserve %.2e nodes %lld (%lld evaluated)", p.depth,
                    p.chamfer, p.eikonal, p.preserve, (long long)p.nodes, (long long)p.evaluated);
      pr.update(p.iter, d);
    });
    pr.done();
    std::printf("surface Chamfer to the target: %.4e before, %.4e after (%.1fx); loss form (vertices to target "
                "samples) %.4e -> %.4e\n",
                rep.chamfer_before, rep.chamfer_after, rep.chamfer_before / std::max(rep.chamfer_after, 1e-30),
                rep.vertex_chamfer_before, rep.vertex_chamfer_after);
    metrics["chamfer_before"] = rep.chamfer_before;
    metrics["chamfer_after"] = rep.chamfer_after;
    metrics["vertex_chamfer_before"] = rep.vertex_chamfer_before;
    metrics["vertex_chamfer_after"] = rep.vertex_chamfer_after;
    metrics["octree_nodes_per_depth"] = rep.nodes_per_depth;
    metrics["node_evaluations_fraction"] = double(rep.nodes_evaluated) / double(std::max<std::int64_t>(rep.nodes_stepped, 1));
    metrics["missed_sign_changes"] = rep.missed_sign_changes;
    metrics["depths"] = eo.depths;
  }
  if (colour) {
    const std::vector<Camera> cams = ds ? ds->cameras : sphere_cameras(o.views, 2.5, 256, 256, 0.9);
    optim::ColourEditOptions co = o.colour;
    co.seed = g.seed;
    Progress pr("colour", co.iters, g.quiet);
    const auto rep = optim::colour_edit(model, target, diff.painted, cams, co, [&](const optim::ColourEditProgress& p) {
      char d[64];
      std::snprintf(d, sizeof d, "loss %.3e", p.loss);
      pr.update(p.iter, d);
    });
    pr.done();
    std::printf("colour: %lld pairs from %lld cameras (%lld painted), cache %lld of %lld samples\n", (long long)rep.pairs,
                (long long)rep.cameras, (long long)rep.painted_pairs, (long long)rep.cached_samples,
                (long long)rep.total_samples);
    std::printf("mean colour error on painted vertices: %.4f before, %.4f after; elsewhere %.4f -> %.4f\n",
                rep.painted_error_before, rep.painted_error_after, rep.unpainted_error_before, rep.unpainted_error_after);
    metrics["painted_error_before"] = rep.painted_error_before;
    metrics["painted_error_after"] = rep.painted_error_after;
    metrics["unpainted_error_before"] = rep.unpainted_error_before;
    metrics["unpainted_error_after"] = rep.unpainted_error_after;
    metrics["painted_vertices_seen"] = rep.painted_vertices_seen;
    metrics["colour_pairs"] = rep.pairs;
  }
  if (before) {
    optim::PreservationOptions po = o.preservation;
    po.height = po.width;
    const Tensorf region = optim::edit_region_points(source, target, diff);
    const auto pr = optim::preservation_psnr(*before, model, region, po);
    std::printf("preservation: PSNR %.2f dB between the source and edited models on %lld of %lld pixels whose rays stay "
                "%.3g from the edit (%d views on a sphere of radius %.2g, %dx%d)\n",
                pr.psnr, (long long)pr.pixels_kept, (long long)pr.pixels_total, double(pr.margin), pr.views, po.radius,
                pr.width, pr.height);
    std::printf("preservation on the object's pixels alone (opacity > 0.5): %.2f dB on %lld pixels\n", pr.object_psnr,
                (long long)pr.object_pixels_kept);
    metrics["preservation_psnr"] = pr.psnr;
    metrics["preservation_object_psnr"] = pr.object_psnr;
    metrics["preservation"] = {{"views", pr.views},           {"width", pr.width},
                               {"height", pr.height},         {"radius", po.radius},
                               {"margin", pr.margin},         {"pixels_kept", pr.pixels_kept},
                               {"pixels_total", pr.pixels_total}, {"object_pixels_kept", pr.object_pixels_kept},
                               {"region_points", region.rows()}};
  }
  save_model(model, o.out);
  std::printf("wrote %s\n", o.out.c_str());
  if (!o.metrics.empty()) {
    write_file_atomic(o.metrics, metrics.dump(2) + "\n");
    std::printf("wrote %s\n", o.metrics.c_str());
  }
  return 0;
}

void declare(CLI::App& sub, Opts& o) {
  bind_model(sub, o.model);
  opt(sub, "--source", o.source, "the mesh before the edit (what mneu extract wrote)").required();
  opt(sub, "--target", o.target, "the edited mesh (.ply or .obj)").required();
  opt(sub, "-o,--output", o.out, "edited model to write (.safetensors)").required();
  opt(sub, "--mode", o.mode, "what the edit changes: geometry, color (vertex colours), or both (geometry, then colour)")
      .choices({{"geometry"}, {"color", {"colour"}}, {"both"}});
  flag(sub, "--force", o.force, "overwrite existing outputs");
  bind_geometry_edit(sub, o.geo);
  const std::string c = "Colour";
  opt(sub, "--color-iters", o.colour.iters, "colour: iterations").min(0).group(c);
  opt(sub, "--color-batch", o.colour.batch, "colour: (vertex, camera) pairs per step").min(1).group(c);
  opt(sub, "--color-lr", o.colour.lr, "colour: Adam learning rate").above(0).group(c);
  opt(sub, "--views", o.views, "colour: cameras on a sphere of radius 2.5 (plus 30 augmentation cameras)").min(1).group(c);
  opt(sub, "--dataset", o.dataset, "colour: this dataset's cameras instead (NeRF-synthetic train split, or NeuS/IDR); "
      "a .pth also takes its scale_mat from a NeuS/IDR folder").group(c);
  const std::string f = "The target's frame (a mesh saved without mneu's comments)";
  opt(sub, "--up", o.up, "the target's axes: file (its mneu comment, else the source's), z, or y (y-up tools, e.g. "
      "Blender's OBJ export)").choices({{"file"}, {"z"}, {"y"}}).group(f);
  opt(sub, "--space", o.space, "the target's coordinates: file (its mneu comment, else the source's), world (the "
      "model's scale_mat) or neus").choices({{"file"}, {"world"}, {"neus"}}).group(f);
  const std::string m = "Metrics";
  opt(sub, "--metrics", o.metrics, "write metrics as JSON here (Chamfer, colour errors, preservation PSNR)").group(m);
  opt(sub, "--metrics-views", o.preservation.views, "preservation: views on a sphere of radius 2.5").min(1).group(m);
  opt(sub, "--metrics-size", o.preservation.width, "preservation: image width = height").min(1).group(m);
  opt(sub, "--metrics-margin", o.preservation.margin, "preservation: rays closer than this to the edit are left out "
      "(NeuS units)").min(0).group(m);
}

Register reg("edit", "propagate an edit of the mesh into the model (geometry: Chamfer + Eikonal on octree grids; colour: painted vertex colours)",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               declare(sub, *o);
               examples(sub, {"mneu edit model.safetensors --source source.ply --target edited.ply -o edited.safetensors",
                              "mneu edit model.safetensors --source source.ply --target painted.ply --mode color "
                              "--color-iters 300 -o painted.safetensors",
                              "mneu edit ckpt_300000.pth --scale-mat data/case --source source.ply --target edited.ply "
                              "--mode both --dataset data/case --metrics m.json -o edited.safetensors",
                              "mneu edit model.safetensors --source source.ply --target edited.ply --octree-depths 6,7 "
                              "--iters-per-depth 30 -o quick.safetensors"});
               return [o, &g] { return run(*o, g); };
             });

}  // namespace edit_cmd
}  // namespace mneu::cli
