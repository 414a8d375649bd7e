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
#include "bind.hpp"
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "render_util.hpp"

namespace mneu::cli {
namespace motion_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;

struct Opts {
  ModelArg model;
  std::string source, target, sequence, output, up = "file";
  ViewOptions views;
  RenderOptions render;
  MotionOptions warp;
  bool force = false;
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

std::string frame_file(const std::string& dir, bool sequence, std::size_t f, int view) {
  fs::path d(dir);
  char buf[40];
  if (sequence) {
    std::snprintf(buf, sizeof buf, "frame_%04zu", f);
    d /= buf;
  }
  std::snprintf(buf, sizeof buf, "view_%03d.png", view);
  return (d / buf).string();
}

int run(const Opts& o, const Globals& g) {
  if (o.target.empty() == o.sequence.empty()) throw UsageError("give exactly one of --target posed.ply or --sequence 'posed_*.ply'");
  check_render(o.render);
  const std::vector<std::string> targets = o.sequence.empty() ? std::vector<std::string>{o.target} : glob_files(o.sequence);
  std::vector<std::string> inputs{o.model.path, o.model.scale_mat, o.source, o.views.dataset};
  inputs.insert(inputs.end(), targets.begin(), targets.end());
  // Every output name, before anything is read at length or written.
  Outputs outs(inputs, o.force);
  outs.folder(o.output);
  const Views v = make_views(o.views);
  for (std::size_t f = 0; f < targets.size(); ++f)
    for (int i : v.index) outs.file_in_folder(frame_file(o.output, !o.sequence.empty(), f, i));

  // Inputs: the model, the source mesh and every posed mesh, each checked against the source.
  const NeusModel model = o.model.load(g, v.scale_mat, o.views.dataset);
  const Eigen::Matrix4d S = model.config().scale_mat;
  const Mesh source_raw = read_mesh(o.source);
  Mesh source = source_raw;
  to_neus_space(source, S, o.source);
  validate_mesh(source, o.source);
  std::vector<std::unique_ptr<MotionWarp>> warps;
  for (const std::string& t : targets) {
    const Mesh posed = read_posed(t, source_raw, S, parse_up_axis(o.up));
    warps.push_back(std::make_unique<MotionWarp>(source, posed, o.warp, o.source, t));
  }
  outs.create_folders();

  RenderOptions ro = o.render;
  const double t_all = now_seconds();
  for (std::size_t f = 0; f < targets.size(); ++f) {
    ro.warp = warps[f].get();
    for (std::size_t k = 0; k < v.cams.size(); ++k) {
      const Camera& c = v.cams[k];
      const int i = v.index[k];
      const std::string file = frame_file(o.output, !o.sequence.empty(), f, i);
      std::error_code ec;
      fs::create_directories(fs::path(file).parent_path(), ec);
      const double t0 = now_seconds();
      const RenderResult r = render_view(model, camera_rays(c), ro, g.seed + std::uint64_t(i),
                                         "frame " + std::to_string(f + 1) + " view " + std::to_string(k + 1), g.quiet);
      write_png(file, to_png(r.rgb, c.width, c.height));
      if (!g.quiet) {
        std::printf("frame %zu/%zu (%s) view %zu/%zu (%s, camera %d): %dx%d in %.1f s -> %s\n", f + 1, targets.size(),
                    targets[f].c_str(), k + 1, v.cams.size(), v.source.c_str(), i, c.width, c.height, now_seconds() - t0,
                    file.c_str());
        std::fflush(stdout);
      }
    }
  }
  std::printf("rendered %zu pose%s x %zu views in %.1f s -> %s (shell %.4g NeuS units)\n", targets.size(),
              targets.size() == 1 ? "" : "s", v.cams.size(), now_seconds() - t_all, o.output.c_str(), warps[0]->shell());
  return 0;
}

Register reg("motion", "render the model in the pose of a posed copy of its mesh (same vertices and faces), by bending rays",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               bind_model(sub, o->model);
               opt(sub, "--source", o->source, "the mesh mneu extracted (.ply or .obj)").required();
               opt(sub, "--target", o->target, "the posed mesh: same vertices and faces, moved");
               opt(sub, "--sequence", o->sequence, "a glob of posed meshes ('posed_*.ply'): one frame each, sorted by name");
               opt(sub, "--up", o->up, "posed meshes' axes: file (their mneu comment, else the source's), z, or y")
                   .choices({{"file"}, {"z"}, {"y"}});
               opt(sub, "-o,--output", o->output, "output folder (view_NNN.png, or frame_NNNN/view_NNN.png)").required();
               bind_views(sub, o->views);
               bind_motion(sub, o->warp);
               bind_render(sub, o->render);
               flag(sub, "--force", o->force, "overwrite existing output files");
               examples(sub, {"mneu motion model.safetensors --source source.ply --target posed.ply --orbit 8 -o posed/",
                              "mneu motion model.safetensors --source source.ply --sequence 'walk_*.ply' --dataset data/case "
                              "--cameras 0 -o walk/"});
               return [o, &g] { return run(*o, g); };
             });

}  // namespace motion_cmd
}  // namespace mneu::cli
