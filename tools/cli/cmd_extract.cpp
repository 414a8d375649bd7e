// mneu extract: a triangle mesh of a model's SDF (or of any SDF volume in a .npy) by marching tetrahedra.
#include <cstdio>
#include <cmath>
#include <optional>
#include <sstream>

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
#include "common.hpp"
#include "io_util.hpp"
#include "progress.hpp"
#include "render_util.hpp"

namespace mneu::cli {
namespace extract_cmd {  // named: the CLI is a unity build

struct Opts {
  std::string model, grid, out, bounds = "-1,-1,-1,1,1,1";
  int res = 128;
  float threshold = 0.f;
  bool force = false, full = false, colors = false;
  int views = 32;
  int octree_depth = 0, octree_k = optim::EditGridOptions{}.octree_k, octree_band = optim::EditGridOptions{}.band;
  std::int64_t max_nodes = optim::EditGridOptions{}.max_nodes;
  std::vector<std::string> octree_from;
  std::string dataset, space = "world", up = "z";
  float eps = 0.2f;
  // Clean-up (mesh/cleanup.hpp): whole components only.
  std::string keep, crop;
  std::int64_t min_component = 0;
  int coarse_step = 0;  // 0: default_coarse_step(res)
  std::string sampler = "fast";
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
  std::vector<float> v;
  std::stringstream ss(s);
  std::string tok;
  while (std::getline(ss, tok, ',')) {
    try {
      std::size_t pos = 0;
      v.push_back(std::stof(tok, &pos));
      if (pos != tok.size()) throw std::invalid_argument(tok);
    } catch (const std::exception&) {
      throw UsageError("--bounds: '" + tok + "' is not a number (expected xmin,ymin,zmin,xmax,ymax,zmax)");
    }
  }
  if (v.size() != 6) throw UsageError("--bounds needs 6 numbers: xmin,ymin,zmin,xmax,ymax,zmax");
  lo << v[0], v[1], v[2];
  hi << v[3], v[4], v[5];
  if (!(lo.array() < hi.array()).all()) throw UsageError("--bounds: each min must be below its max");
}

// The octree the paper describes (optim/edit_grid.hpp): refined by dense samples of the given surfaces,
// the first the source and the second (if given) the edited mesh, whose changes are refined first; SDF
// only at its nodes.
MarchingTetsResult octree_extraction(const Opts& o, const NeusModel& model, const Eigen::Vector3f& lo,
                                     const Eigen::Vector3f& hi) {
  if (o.octree_from.empty() || o.octree_from.size() > 2)
    throw UsageError("--octree-depth needs --octree-from with one mesh (refined all over) or two (source, edited)");
  std::vector<Mesh> meshes;
  for (const auto& f : o.octree_from) {
    meshes.push_back(read_mesh(f));
    to_neus_space(meshes.back(), model.config().scale_mat, f);
    validate_mesh(meshes.back(), f);
  }
  optim::EditGridOptions go;
  go.octree_k = o.octree_k;
  go.band = o.octree_band;
  go.max_nodes = o.max_nodes;
  // The root cube is the grid box (it must be a cube for the octree): the largest side, centred.
  go.root_centre = (lo + hi) * 0.5f;
  go.root_size = (hi - lo).maxCoeff();
  const Mesh& source = meshes.front();
  const Mesh& target = meshes.back();
  const optim::EditGrid eg = meshes.size() == 1 ? optim::edit_grid(source, source, Tensorf(0, 3), o.octree_depth, go)
                                                : optim::edit_grid(source, target, o.octree_depth, go);
  const std::vector<float> ov = evaluate_nodes(model, eg.tm.nodes);
  std::string per_level;
  for (int l = 0; l <= o.octree_depth; ++l) per_level += " " + std::to_string(eg.stats.leaves_at_depth[std::size_t(l)]);
  std::printf("octree depth %d (the rest of the surface at %d), K %d, band %d, budget %s: %lld leaves (per level 0..%d:%s), "
              "%lld nodes, %lld tets from %lld + %lld surface samples (dense grid at this depth: %lld nodes)\n",
              o.octree_depth, eg.rest_depth, o.octree_k, o.octree_band,
              o.max_nodes > 0 ? (std::to_string(o.max_nodes) + " nodes").c_str() : "none", (long long)eg.stats.leaves,
              o.octree_depth, per_level.c_str(), (long long)eg.stats.nodes, (long long)eg.stats.tets,
              (long long)eg.region_samples, (long long)eg.rest_samples, (long long)std::pow((1LL << o.octree_depth) + 1, 3));
  if (eg.over_budget)
    std::fprintf(stderr, "mneu: warning: the edited region alone needs %lld nodes at depth %d, more than --max-nodes %lld\n",
                 (long long)eg.stats.nodes, o.octree_depth, (long long)o.max_nodes);
  return marching_tets(eg.tm, ov.data(), o.threshold);
}

int run(const Opts& o, const Globals& g) {
  if (o.model.empty() == o.grid.empty()) throw UsageError("give a MODEL or --grid sdf.npy (one of them)");
  std::vector<std::string> inputs{o.model, o.grid};
  inputs.insert(inputs.end(), o.octree_from.begin(), o.octree_from.end());
  check_output(o.out, inputs, o.force);
  Eigen::Vector3f lo, hi;
  parse_bounds(o.bounds, lo, hi);
  const UpAxis up = parse_up_axis(o.up);
  CleanupOptions co;
  if (!o.crop.empty()) co.crop = parse_crop(o.crop);
  if (!o.keep.empty() && o.keep != "largest") throw UsageError("--keep: expected 'largest'");
  co.keep_largest = o.keep == "largest";
  co.min_faces = o.min_component;
  if (o.colors && o.model.empty()) throw UsageError("--colors needs a MODEL (colours come from its renders)");
  std::vector<float> values;
  RegularGrid grid;
  std::optional<NeusModel> model;
  if (!o.grid.empty()) {
    const NpyArray a = read_npy(o.grid);
    if (a.shape.size() != 3 || a.shape[0] != a.shape[1] || a.shape[1] != a.shape[2] || a.shape[0] < 2)
      throw Error(o.grid, "shape", "expected an N x N x N array of SDF values (N >= 2)");
    if (!a.is_float()) throw Error(o.grid, "dtype", "expected float32 or float64 values, got " + a.dtype);
    values = a.values_f32();
    grid = make_grid(int(a.shape[0]), lo, hi);
  } else if (o.octree_depth > 0) {
    model.emplace(load_model(o.model));
  } else {
    model.emplace(load_model(o.model));
    grid = make_grid(o.res, lo, hi);
    if (o.full) {
      Progress pr("evaluate", 1, g.quiet);
      values = evaluate_grid(*model, grid);
      pr.done("(" + std::to_string(grid.num_nodes()) + " of " + std::to_string(grid.num_nodes()) + " nodes evaluated)");
    }
  }
  MarchingTetsResult r;
  if (o.octree_depth > 0) {
    if (!model) throw UsageError("--octree-depth needs a MODEL");
    r = octree_extraction(o, *model, lo, hi);
  } else if (model && !o.full) {
    // Without --full: extract/highres.hpp, slab by slab on the active coarse cells, in O(surface) memory; for
    // coarse step 4 (the default up to res 1024) the same mesh as the banded evaluation gave.
    CountProgress pr("evaluate + marching tets", "slabs", g.quiet);
    HighresOptions ho;
    ho.coarse_step = o.coarse_step;
    ho.threshold = o.threshold;
    ho.progress = pr.callback();
    HighresStats hs;
    r = extract_highres(*model, grid, ho, &hs);
    pr.finish("(" + std::to_string(hs.coarse_nodes + hs.fine_evaluated) + " of " + std::to_string(grid.num_nodes()) +
            " nodes evaluated, coarse step " + std::to_string(hs.coarse_step) + ")");
  } else {
    r = marching_tets(grid, values.data(), o.threshold);
  }
  if (r.F.rows() == 0) throw Error(o.model.empty() ? o.grid : o.model, "", "no surface at threshold " + std::to_string(o.threshold) + " inside the bounds");
  Mesh m;
  m.V = std::move(r.V);
  m.F = std::move(r.F);
  r = MarchingTetsResult();
  // Written in the scene's world (the model's scale_mat) unless --space neus, in --up's axes.
  const Eigen::Matrix4d S = model ? model->config().scale_mat : Eigen::Matrix4d::Identity();
  if (co.any()) {
    // Clean-up before colours (no work on floaters); the crop box is in the written file's frame.
    co.crop_transform = file_frame(o.space, S, up);
    const CleanupReport cr = cleanup_mesh(m, co);
    if (m.F.rows() == 0)
      throw Error(o.model.empty() ? o.grid : o.model, o.crop.empty() ? "clean-up" : "--crop " + o.crop,
                  "no component is left of the " + std::to_string(cr.components_before) +
                      " extracted (crop removed " + std::to_string(cr.removed_by_crop) + ", --min-component " +
                      std::to_string(cr.removed_by_size) + "); nothing written");
    if (!g.quiet)
      std::printf("clean-up: %lld of %lld components kept (crop removed %lld, --min-component %lld, --keep largest %lld), "
                  "%lld faces and %lld vertices removed\n",
                  (long long)cr.components_after, (long long)cr.components_before, (long long)cr.removed_by_crop,
                  (long long)cr.removed_by_size, (long long)cr.removed_by_largest, (long long)cr.faces_removed,
                  (long long)cr.vertices_removed);
  }
  m.comments.push_back("mneu extract: marching tetrahedra, " + (o.octree_depth > 0 ? "octree depth " + std::to_string(o.octree_depth) : "res " + std::to_string(grid.n)) + ", threshold " + std::to_string(o.threshold));
  if (o.colors) {
    // A dataset's cameras (NeRF-synthetic or NeuS/IDR; a pair counts only inside its camera's mask), else
    // cameras on a sphere.
    CameraSet cams;
    if (!o.dataset.empty()) cams = read_cameras(o.dataset, "train");
    else cams.cameras = sphere_cameras(o.views, 2.5, 400, 400, 0.9);
    std::size_t masked = 0;
    for (std::size_t i = 0; i < cams.cameras.size(); ++i) masked += cams.has_mask(i);
    // With masks, colour extraction reports progress camera by camera (extract/masked_colours.hpp).
    CountProgress pr("colours", masked > 0 ? "cameras" : "vertex-camera rays", g.quiet);
    ColourExtractionOptions copt;
    copt.eps = o.eps;
    copt.render.sampler = sampler_of(o.sampler);
    copt.render.progress = pr.callback();
    const double t0 = now_seconds();
    const ColourExtraction ce = colour_extraction(*model, m.V, vertex_normals(m), cams, copt);
    m.C = ce.C;
    m.scalars.push_back({"views", ce.views});
    long unseen = 0;
    for (float v : ce.views) unseen += v == 0;
    pr.finish("(" + std::to_string(cams.cameras.size()) + " cameras" +
              (masked > 0 ? ", " + std::to_string(masked) + " with masks" : std::string()) + ", " +
              std::to_string(unseen) + " vertices unseen, grey)");
    if (!g.quiet)
      std::printf("colours: %zu cameras, %lld vertices, %.1f s\n", cams.cameras.size(), (long long)m.V.rows(), now_seconds() - t0);
  }
  // The comments record space, scale_mat and up (extract/space.hpp), so edit/motion/grad map it back.
  to_file_frame(m, o.space, S, up);
  write_mesh(o.out, m);
  const TopologyReport t = topology_report(m.V, m.F);
  std::printf("wrote %s: %lld vertices, %lld faces, %lld components, watertight %s, Euler characteristic %lld\n",
              o.out.c_str(), (long long)m.V.rows(), (long long)m.F.rows(), (long long)t.components,
              t.watertight ? "yes" : "no", (long long)t.euler);
  return 0;
}

Register reg("extract", "extract a triangle mesh from a model (or an SDF grid) by marching tetrahedra",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               sub.add_option("model", o->model, "model file (.safetensors or NeuS .pth)");
               sub.add_option("--grid", o->grid, "an N x N x N .npy of SDF values instead of a model");
               sub.add_option("-o,--output", o->out, "mesh to write (.ply or .obj)")->required();
               sub.add_option("--res", o->res, "grid nodes per axis")->capture_default_str()->check(CLI::Range(2, 4096));
               sub.add_option("--bounds", o->bounds, "grid box in NeuS space: xmin,ymin,zmin,xmax,ymax,zmax")->capture_default_str();
               sub.add_option("--threshold", o->threshold, "sign threshold s (sdf > s is outside)")->capture_default_str();
               sub.add_flag("--force", o->force, "overwrite an existing output");
               sub.add_flag("--colors", o->colors, "colour vertices by volume rendering (normal and depth tests)");
               sub.add_option("--views", o->views, "--colors: cameras on a sphere of radius 2.5")->capture_default_str();
               sub.add_option("--dataset", o->dataset, "--colors: use this dataset's cameras, NeRF-synthetic or NeuS/IDR "
                              "(cameras_sphere.npz); where a camera has a mask, only vertices inside it take its colour");
               sub.add_option("--eps", o->eps, "--colors: depth-test tolerance (NeuS units)")->capture_default_str();
               add_sampler_option(sub, o->sampler);
               sub.add_option("--octree-depth", o->octree_depth, "extract on an octree of this depth L instead of a grid (0: grid)")->capture_default_str()->check(CLI::Range(0, 12));
               sub.add_option("--octree-k", o->octree_k, "octree: a cell with at least K surface samples splits")->capture_default_str()->check(CLI::PositiveNumber);
               sub.add_option("--octree-band", o->octree_band, "octree: rings of cells around the surface at each depth")->capture_default_str()->check(CLI::NonNegativeNumber);
               sub.add_option("--octree-from", o->octree_from, "octree: the mesh whose surface refines it, or two: source and "
                              "edited (their changes at full depth first)");
               sub.add_option("--max-nodes", o->max_nodes, "octree: node budget; the surface away from the edit is refined "
                              "less until the tree fits (0: none)")->capture_default_str()->check(CLI::NonNegativeNumber);
               sub.add_option("--space", o->space, "coordinates of the written mesh: world (the model's scale_mat) or neus")
                   ->capture_default_str()->check(CLI::IsMember({"world", "neus"}));
               sub.add_flag("--full", o->full, "evaluate every grid node, not only the band near the surface (default: "
                            "extract/highres.hpp, slab by slab in bounded memory)");
               sub.add_option("--coarse-step", o->coarse_step, "without --full: fine cells per coarse cell (0: 4 up to res 1024, 8 above)")
                   ->capture_default_str()->check(CLI::Range(0, 64));
               sub.add_option("--up", o->up, "axis convention of the written mesh: z (Blender PLY, the scene's world) or y "
                              "(x' = x, y' = z, z' = -y)")->capture_default_str()->check(CLI::IsMember({"z", "y"}));
               sub.add_option("--keep", o->keep, "clean-up: 'largest' keeps only the largest connected component")
                   ->check(CLI::IsMember({"largest"}));
               sub.add_option("--min-component", o->min_component, "clean-up: drop connected components under N triangles")
                   ->capture_default_str()->check(CLI::NonNegativeNumber);
               sub.add_option("--crop", o->crop, "clean-up: keep the components with a vertex in this box of the written "
                              "frame (space and up): xmin,ymin,zmin,xmax,ymax,zmax");
               return [o, &g] { return run(*o, g); };
             });

}  // namespace extract_cmd
}  // namespace mneu::cli
