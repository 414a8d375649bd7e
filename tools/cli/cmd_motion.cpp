// mneu motion: render a model in a new pose given by a posed copy of its mesh, by bending rays
// through the warp of extract/motion.hpp; no retraining.
//
//   mneu motion MODEL --source source.ply --target posed.ply (--orbit K | --dataset DIR) -o DIR
//       -> DIR/view_NNN.png
//   mneu motion MODEL --source source.ply --sequence 'posed_*.ply' (--orbit K | --dataset DIR) -o DIR
//       -> DIR/frame_NNNN/view_NNN.png, one frame per posed mesh in sorted name order
// Meshes are read in the space their PLY comments name (extract/space.hpp), so the world-space mesh of
// `mneu extract` posed in Blender works; a posed mesh whose file lost mneu's comments (Blender's
// exporter drops them) is taken to be in the source mesh's space. Every input is read and checked,
// and every output name checked, before the first image is written.
#include <fnmatch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>

#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/extract/motion.hpp>
#include <mneu/extract/space.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "progress.hpp"
#include "render_util.hpp"

namespace mneu::cli {
namespace motion_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;

struct Opts {
  std::string model, source, target, sequence, dataset, split = "test", output, size, up = "file";
  int orbit = 0, samples = 64, importance = 64, neighbours = 16;
  double radius = kOrbitRadius, fov = kOrbitFov, elevation = kOrbitElevation, shell = 0;
  bool white = false, force = false;
  std::string sampler = "fast";
};

// The files matching a glob in its directory part's folder (the pattern applies to the file name),
// sorted by name.
std::vector<std::string> glob_files(const std::string& pattern) {
  const fs::path p(pattern);
  const fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  const std::string name = p.filename().string();
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(pattern, "", "the folder " + dir.string() + " does not exist");
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir, ec))
    if (e.is_regular_file(ec) && fnmatch(name.c_str(), e.path().filename().string().c_str(), 0) == 0)
      out.push_back((p.has_parent_path() ? (dir / e.path().filename()) : e.path().filename()).string());
  std::sort(out.begin(), out.end());
  if (out.empty()) throw Error(pattern, "", "no file matches");
  return out;
}

// A posed mesh without mneu's comments takes the source's (space, scale_mat, up); --up overrides its axes.
Mesh read_posed(const std::string& path, const Mesh& source_raw, const Eigen::Matrix4d& S, UpAxis up) {
  Mesh m = read_mesh(path);
  inherit_frame(m, source_raw);
  to_neus_space(m, S, path, up);
  return m;
}

int run(const Opts& o, const Globals& g) {
  if ((o.orbit > 0) == !o.dataset.empty()) throw UsageError("give exactly one of --orbit K or --dataset DIR");
  if (o.target.empty() == o.sequence.empty()) throw UsageError("give exactly one of --target posed.ply or --sequence 'posed_*.ply'");
  if (o.samples < 2) throw UsageError("--samples must be at least 2");
  if (o.importance < 0 || o.importance % 4 != 0)
    throw UsageError("--importance must be a non-negative multiple of 4 (4 up-sampling steps)");
  if (o.shell < 0) throw UsageError("--shell must be >= 0 (0: 6 mean edge lengths)");
  if (o.neighbours < 4 || o.neighbours > 64) throw UsageError("--neighbours must be in [4, 64]");
  int w = 200, h = 150;
  if (!o.size.empty() && !parse_size(o.size, w, h))
    throw UsageError("--size must be WxH with positive integers, e.g. 320x240 (got '" + o.size + "')");
  if (o.orbit > 0) {
    if (!(o.radius > 1.0)) throw UsageError("--radius must exceed 1 (the cameras must be outside the unit sphere)");
    if (!(o.fov > 0 && o.fov < 3.1)) throw UsageError("--fov must be in (0, 3.1) radians");
  }
  const std::vector<std::string> targets = o.sequence.empty() ? std::vector<std::string>{o.target} : glob_files(o.sequence);
  std::vector<std::string> inputs{o.model, o.source};
  inputs.insert(inputs.end(), targets.begin(), targets.end());

  // Cameras.
  std::vector<Camera> cams;
  std::string cam_source;
  if (o.orbit > 0) {
    cams = orbit_cameras(o.orbit, o.radius, o.elevation, w, h, o.fov);
    cam_source = "orbit";
  } else {
    cams = read_dataset(o.dataset, o.split).cameras;
    if (!o.size.empty()) resample_cameras(cams, w, h);
    cam_source = o.dataset + " (" + o.split + ")";
  }

  // Every output name, before anything is read at length or written.
  const fs::path dir(o.output);
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) throw Error(o.output, "", "exists and is not a directory");
  auto frame_dir = [&](std::size_t f) {
    if (o.sequence.empty()) return dir;
    char buf[32];
    std::snprintf(buf, sizeof buf, "frame_%04zu", f);
    return dir / buf;
  };
  auto name = [&](std::size_t f, std::size_t i) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "view_%03zu.png", i);
    return (frame_dir(f) / buf).string();
  };
  for (std::size_t f = 0; f < targets.size(); ++f)
    for (std::size_t i = 0; i < cams.size(); ++i) check_output(name(f, i), inputs, o.force);

  // Inputs: the model, the source mesh and every posed mesh, each checked against the source.
  const NeusModel model = load_model_arg(o.model, std::nullopt);
  const Eigen::Matrix4d S = model.config().scale_mat;
  const Mesh source_raw = read_mesh(o.source);
  Mesh source = source_raw;
  to_neus_space(source, S, o.source);
  validate_mesh(source, o.source);
  MotionOptions mo;
  mo.neighbours = o.neighbours;
  mo.shell = o.shell;
  std::vector<std::unique_ptr<MotionWarp>> warps;
  for (const std::string& t : targets) {
    const Mesh posed = read_posed(t, source_raw, S, parse_up_axis(o.up));
    warps.push_back(std::make_unique<MotionWarp>(source, posed, mo, o.source, t));
  }

  RenderOptions ro;
  ro.n_samples = o.samples;
  ro.n_importance = o.importance;
  ro.white_background = o.white;
  ro.sampler = sampler_of(o.sampler);
  const double t_all = now_seconds();
  for (std::size_t f = 0; f < targets.size(); ++f) {
    fs::create_directories(frame_dir(f), ec);
    if (ec) throw Error(frame_dir(f).string(), "", "cannot create directory: " + ec.message());
    ro.warp = warps[f].get();
    for (std::size_t i = 0; i < cams.size(); ++i) {
      const Camera& c = cams[i];
      const double t0 = now_seconds();
      CountProgress pr("frame " + std::to_string(f + 1) + " view " + std::to_string(i + 1), "rays", g.quiet);
      RenderOptions rv = ro;
      rv.progress = pr.callback();
      const RenderResult r = render_rays(model, camera_rays(c), rv, g.seed + i);
      write_png(name(f, i), to_png(r.rgb, c.width, c.height));
      if (!g.quiet) {
        std::printf("frame %zu/%zu (%s) view %zu/%zu (%s): %dx%d in %.1f s -> %s\n", f + 1, targets.size(),
                    targets[f].c_str(), i + 1, cams.size(), cam_source.c_str(), c.width, c.height, now_seconds() - t0,
                    name(f, i).c_str());
        std::fflush(stdout);
      }
    }
  }
  std::printf("rendered %zu pose%s x %zu views in %.1f s -> %s (shell %.4g NeuS units)\n", targets.size(),
              targets.size() == 1 ? "" : "s", cams.size(), now_seconds() - t_all, o.output.c_str(), warps[0]->shell());
  return 0;
}

Register reg("motion", "render the model in the pose of a posed copy of its mesh (same vertices and faces), by bending rays",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               sub.add_option("model", o->model, "model file (.safetensors, or an official .pth)")->required();
               sub.add_option("--source", o->source, "the mesh mneu extracted (.ply or .obj)")->required();
               sub.add_option("--target", o->target, "the posed mesh: same vertices and faces, moved");
               sub.add_option("--up", o->up, "posed meshes' axes: file (their mneu comment, else the source's), z, or y")->capture_default_str()->check(CLI::IsMember({"file", "z", "y"}));
               sub.add_option("--sequence", o->sequence, "a glob of posed meshes ('posed_*.ply'): one frame each, sorted by name");
               sub.add_option("-o,--output", o->output, "output directory (view_NNN.png, or frame_NNNN/view_NNN.png)")->required();
               sub.add_option("--orbit", o->orbit, "render K views on a circle around the object")->check(CLI::PositiveNumber);
               sub.add_option("--dataset", o->dataset, "render the cameras of a dataset directory");
               sub.add_option("--split", o->split, "dataset split (transforms_<split>.json)")->capture_default_str();
               sub.add_option("--size", o->size, "image size WxH (orbit default 200x150; dataset default: its own size)");
               sub.add_option("--radius", o->radius, "orbit camera distance from the centre, NeuS units")->capture_default_str();
               sub.add_option("--elevation", o->elevation, "orbit elevation above the xy plane, degrees")->capture_default_str();
               sub.add_option("--fov", o->fov, "orbit horizontal field of view, radians")->capture_default_str();
               sub.add_option("--shell", o->shell, "warp shell width r, NeuS units (0: 6 mean edge lengths)")->capture_default_str();
               sub.add_option("--neighbours", o->neighbours, "vertices per moving-least-squares fit")->capture_default_str();
               sub.add_flag("--white", o->white, "white background (colour += 1 - weight sum)");
               add_sampler_option(sub, o->sampler);
               sub.add_option("--samples", o->samples, "uniform samples per ray")->capture_default_str();
               sub.add_option("--importance", o->importance, "up-sampled samples per ray (4 steps)")->capture_default_str();
               sub.add_flag("--force", o->force, "overwrite existing output files");
               return [o, &g] { return run(*o, g); };
             });

}  // namespace motion_cmd
}  // namespace mneu::cli
