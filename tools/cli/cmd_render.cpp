// mneu render / mneu query: NeuS's volume renderer on rays or cameras, and the SDF network on points.
//
//   mneu render MODEL --rays rays.npy -o out.npy     rays N x 6 (origin, direction; NeuS space) ->
//                                                    N x 8 float32: r, g, b, depth, weight sum, normal xyz
//   mneu render MODEL --orbit K -o DIR               K views around the object -> DIR/view_NNN.png
//   mneu render MODEL --dataset DIR -o DIR           a NeRF-synthetic dataset's cameras (--split)
//   mneu query MODEL --points pts.npy -o out.npy     N x 3 -> N x (1 + 3 + d_feature) float32:
//                                                    sdf, grad_x sdf, feature
// Colours are R, G, B display values in [0,1] whatever the network's channel order; depth is the
// distance along the ray in units of |direction| (camera rays are unit: NeuS units); normals are
// sum(weights * grad_x sdf) over samples inside the unit sphere (unnormalized, NeuS space).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>

#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "progress.hpp"
#include "render_util.hpp"

namespace mneu::cli {

namespace render_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;

struct RenderOpts {
  std::string model, rays, dataset, split = "test", output, size;
  std::optional<float> scale;
  int orbit = 0;
  double radius = kOrbitRadius, fov = kOrbitFov, elevation = kOrbitElevation;
  bool white = false, exr = false, force = false;
  int samples = 64, importance = 64, outside = -1;
  std::string sampler = "fast";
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

RenderOptions render_options(const RenderOpts& o) {
  if (o.samples < 2) throw UsageError("--samples must be at least 2");
  if (o.importance < 0 || o.importance % 4 != 0)
    throw UsageError("--importance must be a non-negative multiple of 4 (4 up-sampling steps)");
  if (o.outside < -1) throw UsageError("--outside must be -1 (automatic) or a count >= 0");
  RenderOptions ro;
  ro.n_samples = o.samples;
  ro.n_importance = o.importance;
  ro.n_outside = o.outside;
  ro.white_background = o.white;
  ro.sampler = sampler_of(o.sampler);
  return ro;
}

int render_ray_file(const RenderOpts& o, const NeusModel& m, const RenderOptions& ro, const Globals& g) {
  check_output(o.output, {o.model, o.rays}, o.force);
  const Tensorf rays = read_rows(o.rays, 6, "origin xyz, direction xyz");
  for (Eigen::Index r = 0; r < rays.rows(); ++r)
    if (!(rays.row(r).tail<3>().squaredNorm() > 0))
      throw Error(o.rays, "row " + std::to_string(r), "direction is zero");
  const double t0 = now_seconds();
  const RenderResult res = render_rays(m, rays, ro, g.seed);
  Tensorf out(rays.rows(), 8);
  if (rays.rows() > 0) out << res.rgb, res.depth, res.weight_sum, res.normal;
  write_npy(o.output, out);
  std::printf("rendered %ld rays in %.2f s -> %s (N x 8: r g b depth weight_sum nx ny nz)\n", long(rays.rows()),
              now_seconds() - t0, o.output.c_str());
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

int render_views(const RenderOpts& o, const NeusModel& m, const RenderOptions& ro, const Globals& g) {
  int w = 200, h = 150;
  if (!o.size.empty() && !parse_size(o.size, w, h))
    throw UsageError("--size must be WxH with positive integers, e.g. 320x240 (got '" + o.size + "')");
  std::vector<Camera> cams;
  std::string source;
  if (o.orbit > 0) {
    if (!(o.radius > 1.0)) throw UsageError("--radius must exceed 1 (the cameras must be outside the unit sphere)");
    if (!(o.fov > 0 && o.fov < 3.1)) throw UsageError("--fov must be in (0, 3.1) radians");
    cams = orbit_cameras(o.orbit, o.radius, o.elevation, w, h, o.fov);
    source = "orbit";
  } else {
    const Dataset ds = read_dataset(o.dataset, o.split);  // NeRF-synthetic or NeuS/IDR
    cams = ds.cameras;
    if (!o.size.empty()) resample_cameras(cams, w, h);  // same cameras, resampled pixel grid
    source = o.dataset + " (" + o.split + ")";
  }
  const fs::path dir(o.output);
  std::error_code ec;
  if (fs::exists(dir, ec) && !fs::is_directory(dir, ec)) throw Error(o.output, "", "exists and is not a directory");
  auto name = [&](std::size_t i, const char* suffix) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "view_%03zu%s", i, suffix);
    return (dir / buf).string();
  };
  // Every file this run would write is checked before any rendering starts.
  for (std::size_t i = 0; i < cams.size(); ++i) {
    check_output(name(i, ".png"), {o.model}, o.force);
    if (o.exr) {
      check_output(name(i, "_depth.exr"), {o.model}, o.force);
      check_output(name(i, "_normal.exr"), {o.model}, o.force);
    }
  }
  fs::create_directories(dir, ec);
  if (ec) throw Error(o.output, "", "cannot create directory: " + ec.message());
  const double t_all = now_seconds();
  for (std::size_t i = 0; i < cams.size(); ++i) {
    const Camera& c = cams[i];
    const double t0 = now_seconds();
    const Tensorf rays = camera_rays(c);
    CountProgress pr("view " + std::to_string(i + 1) + "/" + std::to_string(cams.size()), "rays", g.quiet);
    RenderOptions rv = ro;
    rv.progress = pr.callback();
    const RenderResult r = render_rays(m, rays, rv, g.seed + i);
    write_png(name(i, ".png"), to_png(r.rgb, c.width, c.height));
    if (o.exr) {
      write_exr(name(i, "_depth.exr"), to_exr(r.depth, c.width, c.height));
      write_exr(name(i, "_normal.exr"), to_exr(r.normal, c.width, c.height));
    }
    if (!g.quiet) {
      const double dt = now_seconds() - t0;
      std::printf("view %zu/%zu (%s): %dx%d in %.1f s (%.0f rays/s) -> %s\n", i + 1, cams.size(), source.c_str(), c.width,
                  c.height, dt, double(rays.rows()) / std::max(dt, 1e-9), name(i, ".png").c_str());
      std::fflush(stdout);
    }
  }
  std::printf("rendered %zu views in %.1f s -> %s%s\n", cams.size(), now_seconds() - t_all, o.output.c_str(),
              o.exr ? " (PNG colour, EXR depth and normal)" : " (PNG)");
  return 0;
}

int run_render(const RenderOpts& o, const Globals& g) {
  const int modes = int(!o.rays.empty()) + int(o.orbit > 0) + int(!o.dataset.empty());
  if (modes != 1) throw UsageError("give exactly one of --rays FILE, --orbit K or --dataset DIR");
  if (o.exr && !o.rays.empty()) throw UsageError("--exr applies to image renders (--orbit, --dataset)");
  if (!o.size.empty() && !o.rays.empty()) throw UsageError("--size applies to image renders (--orbit, --dataset)");
  const RenderOptions ro = render_options(o);
  const NeusModel m = load_model_arg(o.model, o.scale);
  if (ro.n_outside > 0 && !m.has_background())
    throw Error(o.model, "", "has no background NeRF: --outside must be 0 or -1 (automatic)");
  if (!o.rays.empty()) return render_ray_file(o, m, ro, g);
  return render_views(o, m, ro, g);
}

Register reg_render(
    "render", "render a model: rays from a .npy file, an orbit around the object, or a dataset's cameras",
    [](CLI::App& sub, Globals& g) -> Runner {
      auto o = std::make_shared<RenderOpts>();
      sub.add_option("model", o->model, "model file (.safetensors, or an official .pth)")->required();
      sub.add_option("-o,--output", o->output, "output: .npy file for --rays, directory for --orbit/--dataset")->required();
      sub.add_option("--rays", o->rays, "N x 6 float32/float64 .npy: origin xyz, direction xyz in NeuS space; writes "
                                        "N x 8 float32 (r g b depth weight_sum nx ny nz)");
      sub.add_option("--orbit", o->orbit, "render K views on a circle around the object (view_NNN.png)")
          ->check(CLI::PositiveNumber);
      sub.add_option("--dataset", o->dataset, "render the cameras of a NeRF-synthetic dataset directory");
      sub.add_option("--split", o->split, "dataset split (transforms_<split>.json)")->capture_default_str();
      sub.add_option("--size", o->size, "image size WxH (orbit default 200x150; dataset default: its own size)");
      sub.add_option("--radius", o->radius, "orbit camera distance from the centre, NeuS units")->capture_default_str();
      sub.add_option("--elevation", o->elevation, "orbit elevation above the xy plane, degrees")->capture_default_str();
      sub.add_option("--fov", o->fov, "orbit horizontal field of view, radians")->capture_default_str();
      sub.add_flag("--exr", o->exr, "also write view_NNN_depth.exr (1 channel) and view_NNN_normal.exr (3 channels)");
      sub.add_flag("--white", o->white, "white background (colour += 1 - weight sum)");
      add_sampler_option(sub, o->sampler);
      sub.add_option("--samples", o->samples, "uniform samples per ray")->capture_default_str();
      sub.add_option("--importance", o->importance, "up-sampled samples per ray (4 steps)")->capture_default_str();
      sub.add_option("--outside", o->outside, "background NeRF samples (-1: 32 if the model has one, else 0)")
          ->capture_default_str();
      add_scale_option(sub, o->scale);
      sub.add_flag("--force", o->force, "overwrite existing output files");
      return [o, &g] { return run_render(*o, g); };
    });

// ---- query ----

struct QueryOpts {
  std::string model, points, output;
  std::optional<float> scale;
  bool force = false;
};

int run_query(const QueryOpts& o, const Globals&) {
  check_output(o.output, {o.model, o.points}, o.force);
  const Tensorf pts = read_rows(o.points, 3, "points xyz in NeuS space");
  const NeusModel m = load_model_arg(o.model, o.scale);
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
                     sub.add_option("model", o->model, "model file (.safetensors, or an official .pth)")->required();
                     sub.add_option("--points", o->points, "N x 3 float32/float64 .npy, NeuS space")->required();
                     sub.add_option("-o,--output", o->output, "N x (1 + 3 + d_feature) float32 .npy to write")->required();
                     add_scale_option(sub, o->scale);
                     sub.add_flag("--force", o->force, "overwrite an existing output file");
                     return [o, &g] { return run_query(*o, g); };
                   });

}  // namespace render_cmd
}  // namespace mneu::cli
