// mneu render / mneu query: NeuS's volume renderer on rays or cameras, and the SDF network on points.
//
//   mneu render MODEL --rays rays.npy -o out.npy     rays N x 6 (origin, direction; NeuS space) ->
//                                                    N x 8 float32: r, g, b, depth, weight sum, normal xyz
//   mneu render MODEL --orbit K -o DIR               K views around the object -> DIR/view_NNN.png
//   mneu render MODEL --dataset DIR -o DIR           a dataset's cameras (all, or --cameras 0,5,10)
//   mneu query MODEL --points pts.npy -o out.npy     N x 3 -> N x (1 + 3 + d_feature) float32:
//                                                    sdf, grad_x sdf, feature
// Colours are R, G, B display values in [0,1] whatever the network's channel order; depth is the
// distance along the ray in units of |direction| (camera rays are unit: NeuS units); normals are
// sum(weights * grad_x sdf) over samples inside the unit sphere (unnormalized, NeuS space).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>

#include <nlohmann/json.hpp>

#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include "bind.hpp"
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "render_util.hpp"

namespace mneu::cli {

namespace render_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;

struct RenderOpts {
  ModelArg model;
  std::string rays, output;
  ViewOptions views;
  RenderOptions render;
  bool exr = false, force = false, json = false;
};

// An N x cols float array from a .npy file, every value finite; Error naming the file otherwise.
Tensorf read_rows(const std::string& path, int cols, const char* what) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(path, "", "no such file");
  const NpyArray a = read_npy(path);
  auto shape = [&] {
    std::string s = "[";
    for (std::size_t i = 0; i < a.shape.size(); ++i) s += (i ? ", " : "") + std::to_string(a.shape[i]);
    return s + "]";
  };
  if (!a.is_float() || a.shape.size() != 2 || a.shape[1] != cols)
    throw Error(path, "", std::string("expected an N x ") + std::to_string(cols) + " float32 or float64 array (" + what +
                              "), got dtype " + a.dtype + " shape " + shape());
  const Tensorf t = a.tensor_f32();
  for (Eigen::Index r = 0; r < t.rows(); ++r)
    if (!t.row(r).allFinite()) throw Error(path, "row " + std::to_string(r), "NaN or infinite value");
  return t;
}

int render_ray_file(const RenderOpts& o, const Globals& g) {
  Outputs outs({o.model.path, o.model.scale_mat, o.rays}, o.force);
  outs.file(o.output, OutKind::Array);
  const Tensorf rays = read_rows(o.rays, 6, "origin xyz, direction xyz");
  for (Eigen::Index r = 0; r < rays.rows(); ++r)
    if (!(rays.row(r).tail<3>().squaredNorm() > 0)) throw Error(o.rays, "row " + std::to_string(r), "direction is zero");
  const NeusModel m = o.model.load(g);
  if (o.render.n_outside > 0 && !m.has_background())
    throw Error(o.model.path, "", "has no background NeRF: --outside must be 0 or -1 (automatic)");
  outs.create_folders();
  const double t0 = now_seconds();
  const RenderResult res = render_rays(m, rays, o.render, g.seed);
  Tensorf out(rays.rows(), 8);
  if (rays.rows() > 0) out << res.rgb, res.depth, res.weight_sum, res.normal;
  write_npy(o.output, out);
  const double dt = now_seconds() - t0;
  if (o.json)
    std::printf("%s\n", nlohmann::json{{"output", o.output}, {"rays", rays.rows()}, {"seconds", dt},
                                       {"columns", {"r", "g", "b", "depth", "weight_sum", "nx", "ny", "nz"}}}
                            .dump(2)
                            .c_str());
  else
    std::printf("rendered %ld rays in %.2f s -> %s (N x 8: r g b depth weight_sum nx ny nz)\n", long(rays.rows()), dt,
                o.output.c_str());
  return 0;
}

ImageF to_exr(const Tensorf& v, int w, int h) {
  ImageF img;
  img.width = w;
  img.height = h;
  img.channels = int(v.cols());
  img.data.assign(v.data(), v.data() + v.size());  // row-major: pixels in order, channels interleaved
  return img;
}

std::string view_file(const std::string& dir, int index, const char* suffix) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "view_%03d%s", index, suffix);
  return (fs::path(dir) / buf).string();
}

int render_views(const RenderOpts& o, const Globals& g) {
  // Every file this run would write is checked before the model is read or anything rendered.
  Outputs outs({o.model.path, o.model.scale_mat, o.views.dataset}, o.force);
  outs.folder(o.output);
  const Views v = make_views(o.views);  // options checked, the dataset read
  for (int i : v.index) {
    outs.file_in_folder(view_file(o.output, i, ".png"));
    if (o.exr) {
      outs.file_in_folder(view_file(o.output, i, "_depth.exr"));
      outs.file_in_folder(view_file(o.output, i, "_normal.exr"));
    }
  }
  const NeusModel m = o.model.load(g, v.scale_mat, o.views.dataset);
  if (o.render.n_outside > 0 && !m.has_background())
    throw Error(o.model.path, "", "has no background NeRF: --outside must be 0 or -1 (automatic)");
  outs.create_folders();
  const double t_all = now_seconds();
  nlohmann::json written = nlohmann::json::array();
  for (std::size_t k = 0; k < v.cams.size(); ++k) {
    const Camera& c = v.cams[k];
    const int i = v.index[k];
    const double t0 = now_seconds();
    const Tensorf rays = camera_rays(c);
    const RenderResult r = render_view(m, rays, o.render, g.seed + std::uint64_t(i),
                                       "view " + std::to_string(k + 1) + "/" + std::to_string(v.cams.size()), g.quiet || o.json);
    write_png(view_file(o.output, i, ".png"), to_png(r.rgb, c.width, c.height));
    if (o.exr) {
      write_exr(view_file(o.output, i, "_depth.exr"), to_exr(r.depth, c.width, c.height));
      write_exr(view_file(o.output, i, "_normal.exr"), to_exr(r.normal, c.width, c.height));
    }
    const double dt = now_seconds() - t0;
    const Eigen::Vector3d eye = c.centre(), up = -c.c2w.block<3, 1>(0, 1);
    written.push_back({{"camera", i}, {"file", view_file(o.output, i, ".png")}, {"width", c.width},
                       {"height", c.height}, {"eye", {eye.x(), eye.y(), eye.z()}}, {"up", {up.x(), up.y(), up.z()}},
                       {"seconds", dt}});
    if (!g.quiet && !o.json) {
      std::printf("view %zu/%zu (%s, camera %d): %dx%d in %.1f s (%.0f rays/s) -> %s\n", k + 1, v.cams.size(),
                  v.source.c_str(), i, c.width, c.height, dt, double(rays.rows()) / std::max(dt, 1e-9),
                  view_file(o.output, i, ".png").c_str());
      std::fflush(stdout);
    }
  }
  if (o.json) {
    std::printf("%s\n", nlohmann::json{{"output", o.output}, {"cameras", v.source}, {"exr", o.exr}, {"views", written},
                                       {"seconds", now_seconds() - t_all}}
                            .dump(2)
                            .c_str());
    return 0;
  }
  std::printf("rendered %zu views in %.1f s -> %s%s\n", v.cams.size(), now_seconds() - t_all, o.output.c_str(),
              o.exr ? " (PNG colour, EXR depth and normal)" : " (PNG)");
  return 0;
}

int run_render(const RenderOpts& o, const Globals& g) {
  const int modes = int(!o.rays.empty()) + int(o.views.orbit > 0) + int(!o.views.dataset.empty());
  if (modes != 1) throw UsageError("give exactly one of --rays FILE, --orbit K or --dataset DIR");
  if (o.exr && !o.rays.empty()) throw UsageError("--exr applies to image renders (--orbit, --dataset)");
  if (!o.views.size.empty() && !o.rays.empty()) throw UsageError("--size applies to image renders (--orbit, --dataset)");
  if (!o.views.cameras.empty() && !o.rays.empty()) throw UsageError("--cameras applies to image renders (--orbit, --dataset)");
  check_render(o.render);
  if (!o.rays.empty()) return render_ray_file(o, g);
  return render_views(o, g);
}

Register reg_render(
    "render", "render a model: rays from a .npy file, an orbit around the object, or a dataset's cameras",
    [](CLI::App& sub, Globals& g) -> Runner {
      auto o = std::make_shared<RenderOpts>();
      bind_model(sub, o->model);
      opt(sub, "-o,--output", o->output, "output: .npy file for --rays, folder for --orbit/--dataset").required();
      opt(sub, "--rays", o->rays, "N x 6 float32/float64 .npy: origin xyz, direction xyz in NeuS space; writes "
          "N x 8 float32 (r g b depth weight_sum nx ny nz)");
      bind_views(sub, o->views);
      flag(sub, "--exr", o->exr, "also write view_NNN_depth.exr (1 channel) and view_NNN_normal.exr (3 channels)");
      bind_render(sub, o->render);
      bind_fast_importance(sub, o->render.fast_importance);
      flag(sub, "--force", o->force, "overwrite existing output files");
      flag(sub, "--json", o->json, "print what was written (files, sizes, times) as one JSON object");
      examples(sub, {"mneu render model.safetensors --orbit 8 --size 320x240 -o views/",
                     "mneu render ckpt_300000.pth --dataset data/case --cameras 0,5,10 --size 400x300 -o views/",
                     "mneu render ckpt_300000.pth --scale-mat data/case --orbit 24 --orbit-up -y --exr -o orbit/",
                     "mneu render model.safetensors --rays rays.npy -o out.npy"});
      return [o, &g] { return run_render(*o, g); };
    });

// ---- query ----

struct QueryOpts {
  ModelArg model;
  std::string points, output;
  bool force = false;
};

int run_query(const QueryOpts& o, const Globals& g) {
  Outputs outs({o.model.path, o.model.scale_mat, o.points}, o.force);
  outs.file(o.output, OutKind::Array);
  const Tensorf pts = read_rows(o.points, 3, "points xyz in NeuS space");
  const NeusModel m = o.model.load(g);
  outs.create_folders();
  const int df = m.config().sdf.d_feature();
  Tensorf out(pts.rows(), 4 + df);
  if (pts.rows() > 0) {
    const SdfValues v = m.sdf_infer(pts, true, true);
    out << v.sdf, v.gradient, v.feature;
  }
  write_npy(o.output, out);
  std::printf("queried %ld points -> %s (N x %d: sdf, grad_x sdf xyz, %d features)\n", long(pts.rows()),
              o.output.c_str(), 4 + df, df);
  return 0;
}

Register reg_query("query", "evaluate the SDF network at points: sdf, its gradient and the feature vector",
                   [](CLI::App& sub, Globals& g) -> Runner {
                     auto o = std::make_shared<QueryOpts>();
                     bind_model(sub, o->model);
                     opt(sub, "--points", o->points, "N x 3 float32/float64 .npy, NeuS space").required();
                     opt(sub, "-o,--output", o->output, "N x (1 + 3 + d_feature) float32 .npy to write").required();
                     flag(sub, "--force", o->force, "overwrite an existing output file");
                     examples(sub, {"mneu query model.safetensors --points pts.npy -o sdf.npy"});
                     return [o, &g] { return run_query(*o, g); };
                   });

}  // namespace render_cmd
}  // namespace mneu::cli
