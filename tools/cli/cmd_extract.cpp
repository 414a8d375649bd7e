// mneu extract: a triangle mesh of a model's SDF (or of any SDF volume in a .npy) by marching tetrahedra.
// Order of work: every option checked, the output name checked, every input read (model, meshes,
// dataset cameras), and only then the extraction.
#include <cstdio>
#include <cmath>
#include <optional>
#include <sstream>

#include <nlohmann/json.hpp>

#include <mneu/core/npy.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/mesh/cleanup.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/extract/highres.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/mesh/topology.hpp>
#include <mneu/extract/masked_colours.hpp>
#include <mneu/optim/edit_grid.hpp>
#include "bind.hpp"
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"

namespace mneu::cli {
namespace extract_cmd {  // named: the CLI is a unity build

struct Opts {
  ModelArg model;
  std::string grid, out, bounds = "-1,-1,-1,1,1,1";
  int res = 128;
  bool force = false, full = false, colors = false, json = false;
  int views = 32;
  int octree_depth = 0;
  optim::EditGridOptions octree;  // refinement (--octree-k, --octree-band) and node budget (--max-nodes)
  HighresOptions highres;
  ColourExtractionOptions colour;
  std::vector<std::string> octree_from;
  std::string dataset, space = "world", up = "z";
  // Clean-up (mesh/cleanup.hpp): whole components only.
  std::string keep, crop;
  std::int64_t min_component = 0;
};

std::vector<double> parse_six(const std::string& s, const std::string& opt) {
  std::vector<double> v;
  std::stringstream ss(s);
  std::string tok;
  while (std::getline(ss, tok, ',')) {
    try {
      std::size_t pos = 0;
      v.push_back(std::stod(tok, &pos));
      if (pos != tok.size() || !std::isfinite(v.back())) throw std::invalid_argument(tok);
    } catch (const std::exception&) {
      throw UsageError(opt + ": '" + tok + "' is not a finite number (expected xmin,ymin,zmin,xmax,ymax,zmax)");
    }
  }
  if (v.size() != 6) throw UsageError(opt + " needs 6 numbers: xmin,ymin,zmin,xmax,ymax,zmax");
  return v;
}

// --crop: a box in the written file's frame; an empty (min == max) or inverted (min > max) box is bad usage.
CropBox parse_crop(const std::string& s) {
  const std::vector<double> v = parse_six(s, "--crop");
  CropBox b{Eigen::Vector3d(v[0], v[1], v[2]), Eigen::Vector3d(v[3], v[4], v[5])};
  static const char* axis[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    if (b.lo[a] == b.hi[a])
      throw UsageError("--crop: the box is empty along " + std::string(axis[a]) + " (min = max = " + std::to_string(b.lo[a]) + ")");
    if (b.lo[a] > b.hi[a])
      throw UsageError("--crop: the box is inverted along " + std::string(axis[a]) + " (min " + std::to_string(b.lo[a]) +
                       " > max " + std::to_string(b.hi[a]) + "); expected xmin,ymin,zmin,xmax,ymax,zmax");
  }
  return b;
}

void parse_bounds(const std::string& s, Eigen::Vector3f& lo, Eigen::Vector3f& hi) {
  const std::vector<double> v = parse_six(s, "--bounds");
  lo << float(v[0]), float(v[1]), float(v[2]);
  hi << float(v[3]), float(v[4]), float(v[5]);
  if (!(lo.array() < hi.array()).all()) throw UsageError("--bounds: each min must be below its max");
}

// What the options ask for, checked before any file is touched (UsageError).
struct Plan {
  Eigen::Vector3f lo, hi;
  UpAxis up;
  CleanupOptions cleanup;
};

Plan plan(const Opts& o) {
  if (o.model.path.empty() == o.grid.empty()) throw UsageError("give a MODEL or --grid sdf.npy (one of them)");
  if (o.colors && o.model.path.empty()) throw UsageError("--colors needs a MODEL (colours come from its renders)");
  if (o.octree_depth > 0 && o.model.path.empty()) throw UsageError("--octree-depth needs a MODEL");
  if (o.octree_depth > 0 && (o.octree_from.empty() || o.octree_from.size() > 2))
    throw UsageError("--octree-depth needs --octree-from with one mesh (refined all over) or two (source, edited)");
  if (!o.octree_from.empty() && o.octree_depth == 0)
    throw UsageError("--octree-from refines the octree of --octree-depth L; give both");
  if (!o.dataset.empty() && !o.colors) throw UsageError("--dataset gives the cameras of --colors; add --colors");
  check_fast_importance(o.colour.render);
  Plan p;
  parse_bounds(o.bounds, p.lo, p.hi);
  p.up = parse_up_axis(o.up);
  if (!o.crop.empty()) p.cleanup.crop = parse_crop(o.crop);
  p.cleanup.keep_largest = o.keep == "largest";
  p.cleanup.min_faces = o.min_component;
  return p;
}

// The extracted surface and how it was found.
struct Surface {
  MarchingTetsResult r;
  int res = 0;
  nlohmann::json stats = nlohmann::json::object();
};

Surface from_grid_file(const Opts& o, const Plan& p) {
  const NpyArray a = read_npy(o.grid);
  if (a.shape.size() != 3 || a.shape[0] != a.shape[1] || a.shape[1] != a.shape[2] || a.shape[0] < 2)
    throw Error(o.grid, "shape", "expected an N x N x N array of SDF values (N >= 2)");
  if (!a.is_float()) throw Error(o.grid, "dtype", "expected float32 or float64 values, got " + a.dtype);
  const std::vector<float> values = a.values_f32();
  const RegularGrid grid = make_grid(int(a.shape[0]), p.lo, p.hi);
  Surface s;
  s.r = marching_tets(grid, values.data(), o.highres.threshold);
  s.res = grid.n;
  s.stats = {{"grid", grid.n}, {"nodes", grid.num_nodes()}};
  return s;
}

// The octree the paper describes (optim/edit_grid.hpp): refined by dense samples of the given surfaces,
// the first the source and the second (if given) the edited mesh, whose changes are refined first; SDF
// only at its nodes.
Surface from_octree(const Opts& o, const Plan& p, const NeusModel& model, const std::vector<Mesh>& meshes, const Globals& g) {
  optim::EditGridOptions go = o.octree;
  // The root cube is the grid box (it must be a cube for the octree): the largest side, centred.
  go.root_centre = (p.lo + p.hi) * 0.5f;
  go.root_size = (p.hi - p.lo).maxCoeff();
  const Mesh& source = meshes.front();
  const Mesh& target = meshes.back();
  const optim::EditGrid eg = meshes.size() == 1 ? optim::edit_grid(source, source, Tensorf(0, 3), o.octree_depth, go)
                                                : optim::edit_grid(source, target, o.octree_depth, go);
  const std::vector<float> ov = evaluate_nodes(model, eg.tm.nodes);
  Surface s;
  s.r = marching_tets(eg.tm, ov.data(), o.highres.threshold);
  const long long dense = (long long)std::pow((1LL << o.octree_depth) + 1, 3);
  s.stats = {{"octree_depth", o.octree_depth}, {"rest_depth", eg.rest_depth}, {"octree_k", go.octree_k},
             {"octree_band", go.band}, {"max_nodes", go.max_nodes}, {"leaves", eg.stats.leaves},
             {"nodes", eg.stats.nodes}, {"tets", eg.stats.tets}, {"dense_nodes", dense},
             {"over_budget", eg.over_budget}};
  if (!g.quiet && !o.json) {
    std::string per_level;
    for (int l = 0; l <= o.octree_depth; ++l) per_level += " " + std::to_string(eg.stats.leaves_at_depth[std::size_t(l)]);
    std::printf("octree depth %d (the rest of the surface at %d), K %d, band %d, budget %s: %lld leaves (per level 0..%d:%s), "
                "%lld nodes, %lld tets from %lld + %lld surface samples (dense grid at this depth: %lld nodes)\n",
                o.octree_depth, eg.rest_depth, go.octree_k, go.band,
                go.max_nodes > 0 ? (std::to_string(go.max_nodes) + " nodes").c_str() : "none", (long long)eg.stats.leaves,
                o.octree_depth, per_level.c_str(), (long long)eg.stats.nodes, (long long)eg.stats.tets,
                (long long)eg.region_samples, (long long)eg.rest_samples, dense);
  }
  if (eg.over_budget)
    std::fprintf(stderr, "mneu: warning: the edited region alone needs %lld nodes at depth %d, more than --max-nodes %lld\n",
                 (long long)eg.stats.nodes, o.octree_depth, (long long)go.max_nodes);
  return s;
}

Surface from_model_grid(const Opts& o, const Plan& p, const NeusModel& model, const Globals& g) {
  const RegularGrid grid = make_grid(o.res, p.lo, p.hi);
  Surface s;
  s.res = grid.n;
  if (o.full) {
    Progress pr("evaluate", 1, g.quiet);
    const std::vector<float> values = evaluate_grid(model, grid);
    pr.done("(" + std::to_string(grid.num_nodes()) + " of " + std::to_string(grid.num_nodes()) + " nodes evaluated)");
    s.r = marching_tets(grid, values.data(), o.highres.threshold);
    s.stats = {{"grid", grid.n}, {"nodes", grid.num_nodes()}, {"evaluations", grid.num_nodes()}};
    return s;
  }
  // Without --full: extract/highres.hpp, slab by slab on the active coarse cells, in O(surface) memory; for
  // coarse step 4 (the default up to res 1024) the same mesh as the banded evaluation gave.
  CountProgress pr("evaluate + marching tets", "slabs", g.quiet);
  HighresOptions ho = o.highres;
  ho.progress = pr.callback();
  HighresStats hs;
  s.r = extract_highres(model, grid, ho, &hs);
  const long long evaluated = (long long)(hs.coarse_nodes + hs.fine_evaluated);
  pr.finish("(" + std::to_string(evaluated) + " of " + std::to_string(grid.num_nodes()) + " nodes evaluated, coarse step " +
          std::to_string(hs.coarse_step) + ")");
  // Evaluations: the coarse nodes and the fine nodes of active cells (a node can be both).
  s.stats = {{"grid", grid.n}, {"nodes", grid.num_nodes()}, {"evaluations", evaluated}, {"coarse_step", hs.coarse_step}};
  return s;
}

nlohmann::json clean(Mesh& m, const Opts& o, Plan& p, const Eigen::Matrix4d& S, const Globals& g) {
  // Clean-up before colours (no work on floaters); the crop box is in the written file's frame.
  p.cleanup.crop_transform = file_frame(o.space, S, p.up);
  const CleanupReport cr = cleanup_mesh(m, p.cleanup);
  if (m.F.rows() == 0)
    throw Error(o.model.path.empty() ? o.grid : o.model.path, o.crop.empty() ? "clean-up" : "--crop " + o.crop,
                "no component is left of the " + std::to_string(cr.components_before) + " extracted (crop removed " +
                    std::to_string(cr.removed_by_crop) + ", --min-component " + std::to_string(cr.removed_by_size) +
                    "); nothing written");
  if (!g.quiet && !o.json)
    std::printf("clean-up: %lld of %lld components kept (crop removed %lld, --min-component %lld, --keep largest %lld), "
                "%lld faces and %lld vertices removed\n",
                (long long)cr.components_after, (long long)cr.components_before, (long long)cr.removed_by_crop,
                (long long)cr.removed_by_size, (long long)cr.removed_by_largest, (long long)cr.faces_removed,
                (long long)cr.vertices_removed);
  return {{"components_before", cr.components_before}, {"components_after", cr.components_after},
          {"faces_removed", cr.faces_removed}, {"vertices_removed", cr.vertices_removed}};
}

// A dataset's cameras (NeRF-synthetic or NeuS/IDR; a pair counts only inside its camera's mask), else
// cameras on a sphere.
nlohmann::json colour(Mesh& m, const Opts& o, const NeusModel& model, const CameraSet& cams, const Globals& g) {
  std::size_t masked = 0;
  for (std::size_t i = 0; i < cams.cameras.size(); ++i) masked += cams.has_mask(i);
  // With masks, colour extraction reports progress camera by camera (extract/masked_colours.hpp).
  CountProgress pr("colours", masked > 0 ? "cameras" : "vertex-camera rays", g.quiet || o.json);
  // The fast sampler's pairs near the depth test's tolerance, rendered again at NeuS's own sample
  // distances (ColourExtractionOptions::recheck_exact): a line of their own (without masks; with them
  // the camera count covers it).
  CountProgress recheck("colours: re-check", "borderline rays", g.quiet || o.json);
  ColourExtractionOptions co = o.colour;
  co.render.progress = pr.callback();
  co.recheck_progress = recheck.callback();
  const ColourExtraction ce = colour_extraction(model, m.V, vertex_normals(m), cams, co);
  if (ce.rechecked > 0 && masked == 0) {
    char margin[32];
    std::snprintf(margin, sizeof margin, "%g", double(co.recheck_margin));
    recheck.finish("(" + std::to_string(ce.rechecked) + " pairs within " + margin + " of the depth test's tolerance)");
  }
  m.C = ce.C;
  m.scalars.push_back({"views", ce.views});
  long unseen = 0;
  for (float v : ce.views) unseen += v == 0;
  pr.finish("(" + std::to_string(cams.cameras.size()) + " cameras" +
            (masked > 0 ? ", " + std::to_string(masked) + " with masks" : std::string()) + ", " +
            std::to_string(ce.pairs) + " visible pairs, " + std::to_string(ce.rechecked) + " borderline re-rendered, " +
            std::to_string(unseen) + " vertices unseen, grey)");
  return {{"cameras", cams.cameras.size()}, {"masked_cameras", masked}, {"unseen_vertices", unseen},
          {"visible_pairs", ce.pairs}, {"rechecked_pairs", ce.rechecked}};
}

int run(const Opts& o, const Globals& g) {
  Plan p = plan(o);
  std::vector<std::string> inputs{o.model.path, o.grid, o.model.scale_mat, o.dataset};
  inputs.insert(inputs.end(), o.octree_from.begin(), o.octree_from.end());
  Outputs outs(inputs, o.force);
  outs.file(o.out, OutKind::Mesh);
  // Inputs, all read before the extraction.
  const double t0 = now_seconds();
  std::optional<CameraSet> ds;
  if (!o.dataset.empty()) ds = read_cameras(o.dataset, "train");
  std::optional<NeusModel> model;
  if (!o.model.path.empty())
    model.emplace(o.model.load(g, ds ? std::optional<Eigen::Matrix4d>(ds->scale_mat) : std::nullopt, o.dataset));
  std::vector<Mesh> meshes;
  for (const auto& f : o.octree_from) {
    meshes.push_back(read_mesh(f));
    to_neus_space(meshes.back(), model->config().scale_mat, f);
    validate_mesh(meshes.back(), f);
  }
  CameraSet cams;
  if (ds) cams = *ds;
  else cams.cameras = sphere_cameras(o.views, 2.5, 400, 400, 0.9);
  outs.create_folders();
  Surface s = !model ? from_grid_file(o, p) : o.octree_depth > 0 ? from_octree(o, p, *model, meshes, g)
                                                                 : from_model_grid(o, p, *model, g);
  if (s.r.F.rows() == 0)
    throw Error(o.model.path.empty() ? o.grid : o.model.path, "",
                "no surface at threshold " + std::to_string(o.highres.threshold) + " inside the bounds");
  Mesh m;
  m.V = std::move(s.r.V);
  m.F = std::move(s.r.F);
  s.r = MarchingTetsResult();
  // Written in the scene's world (the model's scale_mat) unless --space neus, in --up's axes.
  const Eigen::Matrix4d S = model ? model->config().scale_mat : Eigen::Matrix4d::Identity();
  nlohmann::json report{{"output", o.out}, {"extraction", s.stats}, {"space", o.space}, {"up", o.up}};
  if (p.cleanup.any()) report["cleanup"] = clean(m, o, p, S, g);
  m.comments.push_back("mneu extract: marching tetrahedra, " +
                       (o.octree_depth > 0 ? "octree depth " + std::to_string(o.octree_depth) : "res " + std::to_string(s.res)) +
                       ", threshold " + std::to_string(o.highres.threshold));
  if (o.colors) report["colours"] = colour(m, o, *model, cams, g);
  // The comments record space, scale_mat and up (extract/space.hpp), so edit/motion/grad map it back.
  to_file_frame(m, o.space, S, p.up);
  write_mesh(o.out, m);
  const TopologyReport t = topology_report(m.V, m.F);
  report.update({{"vertices", m.V.rows()}, {"faces", m.F.rows()}, {"components", t.components},
                 {"watertight", t.watertight}, {"euler", t.euler}, {"seconds", now_seconds() - t0}});
  if (o.json) {
    std::printf("%s\n", report.dump(2).c_str());
    return 0;
  }
  std::printf("wrote %s: %lld vertices, %lld faces, %lld components, watertight %s, Euler characteristic %lld\n",
              o.out.c_str(), (long long)m.V.rows(), (long long)m.F.rows(), (long long)t.components,
              t.watertight ? "yes" : "no", (long long)t.euler);
  return 0;
}

void declare(CLI::App& sub, Opts& o) {
  bind_model(sub, o.model, "model", false);
  opt(sub, "--grid", o.grid, "an N x N x N .npy of SDF values instead of a model");
  opt(sub, "-o,--output", o.out, "mesh to write (.ply or .obj)").required();
  flag(sub, "--force", o.force, "overwrite an existing output");
  flag(sub, "--json", o.json, "print what was written (counts, times) as one JSON object");
  opt(sub, "--res", o.res, "grid nodes per axis").range(2, 4096).group("Grid");
  opt(sub, "--bounds", o.bounds, "grid box in NeuS space: xmin,ymin,zmin,xmax,ymax,zmax").group("Grid");
  flag(sub, "--full", o.full, "evaluate every grid node, not only the band near the surface (default: "
       "extract/highres.hpp, slab by slab in bounded memory)").group("Grid");
  bind_highres(sub, o.highres);
  opt(sub, "--octree-depth", o.octree_depth, "extract on an octree of this depth L instead of a grid (0: grid)")
      .range(0, 12).group("Octree");
  opt(sub, "--octree-from", o.octree_from, "octree: the mesh whose surface refines it, or two: source and edited "
      "(their changes at full depth first)").list().group("Octree")->expected(1, 2);
  bind_octree(sub, o.octree);
  flag(sub, "--colors", o.colors, "colour vertices by volume rendering (normal and depth tests)").group("Colours");
  opt(sub, "--views", o.views, "--colors: cameras on a sphere of radius 2.5").min(1).group("Colours");
  opt(sub, "--dataset", o.dataset, "--colors: use this dataset's cameras (NeRF-synthetic train split, or NeuS/IDR); "
      "a .pth also takes its scale_mat from a NeuS/IDR folder").group("Colours");
  bind_colour_extraction(sub, o.colour);
  const std::string w = "Written frame and clean-up";
  opt(sub, "--space", o.space, "coordinates of the written mesh: world (the model's scale_mat) or neus")
      .choices({{"world"}, {"neus"}}).group(w);
  opt(sub, "--up", o.up, "axes of the written mesh: z (Blender PLY, the scene's world) or y (x' = x, y' = z, z' = -y)")
      .choices({{"z"}, {"y"}}).group(w);
  opt(sub, "--keep", o.keep, "clean-up: 'largest' keeps only the largest connected component").choices({{"largest"}}).group(w);
  opt(sub, "--min-component", o.min_component, "clean-up: drop connected components under N triangles").min(0).group(w);
  opt(sub, "--crop", o.crop, "clean-up: keep the components with a vertex in this box of the written frame (space "
      "and up): xmin,ymin,zmin,xmax,ymax,zmax").group(w);
}

Register reg("extract", "extract a triangle mesh from a model (or an SDF grid) by marching tetrahedra",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               declare(sub, *o);
               examples(sub, {"mneu extract model.safetensors -o source.ply --res 256 --colors --views 32",
                              "mneu extract ckpt_300000.pth --scale-mat data/case -o source.ply --res 512 --colors "
                              "--dataset data/case --keep largest",
                              "mneu extract model.safetensors -o oct.ply --octree-depth 8 --octree-from source.ply,edited.ply "
                              "--max-nodes 500000",
                              "mneu extract --grid sdf.npy --bounds -1,-1,-1,1,1,1 -o mesh.ply"});
               return [o, &g] { return run(*o, g); };
             });

}  // namespace extract_cmd
}  // namespace mneu::cli
