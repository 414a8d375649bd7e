// mneu bench render: the exact sampler (NeuS's own) and the fast one side by side on the same rays, in
// one run: rays per second, PSNR of fast against exact, network evaluations per ray, the dropped
// weight; and on a coloured extraction, the vertex colours and depth-test decisions of both.
// The default model is the reference architecture (SDF 8 x 256, colour 4 x 256, background NeRF) at
// its geometric initialisation; --model takes any model or official checkpoint, --inv-s sets its
// variance (a young checkpoint raised to inv_s 2000 stands for a sharp, trained one).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>

#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/frozen_density.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/surface_bound.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/optim/colour_edit.hpp>
#include "../cli/common.hpp"
#include "../cli/io_util.hpp"
#include "../cli/options.hpp"
#include "../cli/render_util.hpp"

namespace mneu::cli {
namespace bench_render_cmd {  // named: the CLI is a unity build

using Eigen::Index;
using nlohmann::json;

struct Opts {
  std::string model;
  std::optional<float> scale;
  double inv_s = 0;  // 0: the model's
  int views = 8, width = 96, height = 96;
  double fov = 0.9, radius = 2.5, elevation = 30;
  int colour_res = 64, colour_views = 16;  // the coloured-extraction check (res 0: skip)
  int bound_res = SurfaceBoundOptions{}.resolution;
  int fast_importance = RenderOptions{}.fast_importance;
  std::string save;  // directory for the PyTorch peer (tools/bench/bench_render_torch.py)
  bool json = false;
};

double psnr(const Tensorf& a, const Tensorf& b) {
  const double mse = (a - b).squaredNorm() / double(a.size());
  return mse > 0 ? 10 * std::log10(1.0 / mse) : INFINITY;
}

struct Timed {
  RenderResult r;
  double seconds = 0;
};

Timed timed_render(const NeusModel& m, const Tensorf& rays, const RenderOptions& ro) {
  Timed t;
  const double t0 = now_seconds();
  t.r = render_rays(m, rays, ro);
  t.seconds = now_seconds() - t0;
  return t;
}

json per_ray(const RenderStats& s) {
  const double n = double(std::max<std::int64_t>(s.rays, 1));
  return {{"placement_sdf", s.placement_sdf / n}, {"shading_sdf", s.shading_sdf / n}, {"colour", s.colour / n},
          {"background", s.background / n}, {"terminated_fraction", s.terminated / n},
          {"fewer_samples_fraction", s.fewer_samples / n}, {"network_placed_fraction", s.network_placed / n},
          {"mean_dropped", s.sum_dropped / n}, {"max_dropped", s.max_dropped}};
}

// Per-value errors |a - b| in 1/255 units: mean, 99th percentile and max.
json errors_255(std::vector<double> err) {
  std::sort(err.begin(), err.end());
  double mean = 0;
  for (double e : err) mean += e;
  mean /= double(std::max<std::size_t>(err.size(), 1));
  const double p99 = err.empty() ? 0 : err[std::min(err.size() - 1, std::size_t(0.99 * double(err.size())))];
  return {{"mean", mean}, {"p99", p99}, {"max", err.empty() ? 0.0 : err.back()}};
}

// The colour edit's frozen-density cache (field/frozen_density.hpp) of the visible pairs' rays (at most
// the colour edit's max_pairs, the first ones): the exact sampler at the colour edit's min_weight (the
// reference: its cost does not depend on the pruning), the fast one at min_weight alone, and the fast one
// with the colour edit's budget too (its default): seconds, kept samples and the cached colours'
// difference from the reference. The fast ones use the bench's --bound-res, as its views and extraction do.
json cache_check(const NeusModel& model, const Tensorf& pair_rays, int bound_res, int fast_importance) {
  const optim::ColourEditOptions ceo;
  const Tensorf rays = pair_rays.topRows(std::min<Index>(pair_rays.rows(), Index(ceo.max_pairs)));
  RenderOptions ro = ceo.render;
  ro.bound.resolution = bound_res;
  ro.fast_importance = fast_importance;
  FrozenRays fr[3];
  double sec[3], grew[3], bytes[3];
  for (int s = 0; s < 3; ++s) {
    ro.sampler = s == 0 ? Sampler::exact : Sampler::fast;
    const double rss0 = double(current_rss_bytes()), t0 = now_seconds();
    fr[s] = freeze_rays(model, rays, ro, ceo.min_weight, s == 2 ? ceo.cache_budget : 0.f);
    sec[s] = now_seconds() - t0;
    grew[s] = double(current_rss_bytes()) - rss0;  // what building it left resident (about its arrays)
    const FrozenRays& f = fr[s];
    bytes[s] = 4.0 * double(f.points.size() + f.normals.size() + f.dirs.size() + f.features.size() + f.weights.size() +
                            f.constant_rgb.size() + f.dropped.size() + f.depth.size() + f.weight_sum.size());
  }
  const Tensorf c0 = frozen_colour_infer(model, fr[0]);
  // SDF evaluations per pair ray: to place samples, and with gradient and feature.
  auto per_ray_evaluations = [&] {
    json j = json::array();
    const double n = double(std::max<Index>(rays.rows(), 1));
    for (const FrozenRays& f : fr) j.push_back({{"placement", double(f.placement_sdf) / n}, {"shading", double(f.shading_sdf) / n}});
    return j;
  };
  auto errors = [&](int s) {
    const Tensorf c1 = frozen_colour_infer(model, fr[s]);
    std::vector<double> err;
    for (Index i = 0; i < c0.size(); ++i) err.push_back(255.0 * std::abs(double(c0.data()[i]) - double(c1.data()[i])));
    return errors_255(std::move(err));
  };
  return {{"rays", rays.rows()},
          {"budget", ceo.cache_budget},
          {"seconds_exact", sec[0]},
          {"seconds_fast_min_weight", sec[1]},
          {"seconds_fast", sec[2]},
          {"speedup_min_weight", sec[0] / sec[1]},
          {"speedup", sec[0] / sec[2]},
          {"kept_exact", fr[0].kept()},
          {"kept_fast_min_weight", fr[1].kept()},
          {"kept_fast", fr[2].kept()},
          {"sdf_per_ray", per_ray_evaluations()},
          {"resident_growth_bytes", {grew[0], grew[1], grew[2]}},
          {"array_bytes", {bytes[0], bytes[1], bytes[2]}},
          {"colour_error_255_min_weight", errors(1)},
          {"colour_error_255", errors(2)}};
}

// The coloured-extraction check: a mesh of the model's SDF, its visible pairs and vertex colours from
// sphere cameras with both samplers.
json colour_check(const NeusModel& model, const Opts& o) {
  const RegularGrid grid = make_grid(o.colour_res, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  const std::vector<float> sdf = evaluate_grid(model, grid);
  const MarchingTetsResult mt = marching_tets(grid, sdf.data(), 0.f);
  Mesh mesh;
  mesh.V = mt.V;
  mesh.F = mt.F;
  if (mesh.V.rows() == 0) return {{"skipped", "no surface"}};
  const Tensorf N = vertex_normals(mesh);
  const std::vector<Camera> cams = sphere_cameras(o.colour_views, kNeusCameraDistance, 256, 256, 0.9);
  json j = {{"vertices", mesh.V.rows()}, {"cameras", o.colour_views}};
  ColourExtractionOptions co[2];
  co[0].render.sampler = Sampler::exact;
  co[1].render.sampler = Sampler::fast;
  co[1].render.bound.resolution = o.bound_res;
  co[1].render.fast_importance = o.fast_importance;
  VisiblePairs vp[2];
  double sec[2];
  for (int s = 0; s < 2; ++s) {
    const double t0 = now_seconds();
    vp[s] = visible_pairs(model, mesh.V, N, cams, co[s]);
    sec[s] = now_seconds() - t0;
  }
  // Decisions: the candidates (normal and frustum tests passed) are the same for both; compare which
  // passed the depth test.
  std::vector<std::uint8_t> pass[2];
  for (int s = 0; s < 2; ++s) pass[s].assign(std::size_t(vp[s].candidates), 0);
  for (int s = 0; s < 2; ++s)
    for (std::int64_t c : vp[s].candidate) pass[s][std::size_t(c)] = 1;
  std::int64_t differ = 0;
  for (std::size_t c = 0; c < pass[0].size(); ++c) differ += pass[0][c] != pass[1][c];
  // Vertex colours (mean over the pairs that saw them), in 1/255 units, over vertices both saw.
  Tensorf C[2];
  std::vector<int> seen[2];
  for (int s = 0; s < 2; ++s) {
    C[s] = Tensorf::Zero(mesh.V.rows(), 3);
    seen[s].assign(std::size_t(mesh.V.rows()), 0);
    for (std::size_t k = 0; k < vp[s].vertex.size(); ++k) {
      C[s].row(vp[s].vertex[k]) += vp[s].rgb.row(Index(k));
      ++seen[s][std::size_t(vp[s].vertex[k])];
    }
  }
  std::vector<double> err;
  for (Index v = 0; v < mesh.V.rows(); ++v)
    if (seen[0][std::size_t(v)] > 0 && seen[1][std::size_t(v)] > 0)
      for (int c = 0; c < 3; ++c)
        err.push_back(255.0 * std::abs(C[0](v, c) / seen[0][std::size_t(v)] - C[1](v, c) / seen[1][std::size_t(v)]));
  const json e = errors_255(std::move(err));
  j["candidates"] = vp[0].candidates;
  j["pairs_exact"] = vp[0].vertex.size();
  j["pairs_fast"] = vp[1].vertex.size();
  j["depth_test_agreement"] = vp[0].candidates > 0 ? 1.0 - double(differ) / double(vp[0].candidates) : 1.0;
  j["colour_error_mean_255"] = e["mean"];
  j["colour_error_p99_255"] = e["p99"];
  j["seconds_exact"] = sec[0];
  j["seconds_fast"] = sec[1];
  j["speedup"] = sec[0] / sec[1];
  j["colour_edit_cache"] = cache_check(model, vp[0].rays, o.bound_res, o.fast_importance);
  return j;
}

// rays.npy, exact.npy, fast.npy (N x 3 colours) and meta.json for tools/bench/bench_render_torch.py.
void save_for_peer(const Opts& o, const Tensorf& rays, const Timed& te, const Timed& tf, const NeusModel& m, const json& j) {
  std::filesystem::create_directories(o.save);
  write_npy(o.save + "/rays.npy", rays);
  write_npy(o.save + "/exact.npy", te.r.rgb);
  write_npy(o.save + "/fast.npy", tf.r.rgb);
  json meta = {{"scale", m.config().sdf.scale}, {"inv_s_override", o.inv_s > 0 ? json(o.inv_s) : json(nullptr)},
               {"exact", {{"rays_per_s", j["exact"]["rays_per_s"]}}}, {"fast", {{"rays_per_s", j["fast"]["rays_per_s"]}}}};
  write_file_atomic(o.save + "/meta.json", meta.dump(2));
}

int run(const Opts& o, const Globals& g) {
  NeusModel model = [&] {
    if (o.model.empty()) return NeusModel(ModelConfig::neus(), g.seed);
    LoadOptions lo;
    lo.scale = o.scale;
    return load_model(o.model, lo);
  }();
  if (o.inv_s > 0) {
    ad::Var<float> v = model.variance();  // shares the parameter's node
    v.mutable_value()(0, 0) = float(std::log(o.inv_s) / 10.0);
  }
  const std::vector<Camera> cams = orbit_cameras(o.views, o.radius, o.elevation, o.width, o.height, o.fov);
  const Index per = Index(o.width) * o.height;
  Tensorf rays(per * Index(cams.size()), 6);
  for (std::size_t v = 0; v < cams.size(); ++v) rays.middleRows(Index(v) * per, per) = camera_rays(cams[v]);
  RenderOptions exact, fast;
  exact.sampler = Sampler::exact;
  fast.sampler = Sampler::fast;
  fast.bound.resolution = o.bound_res;
  fast.fast_importance = o.fast_importance;
  const double tb = now_seconds();
  const auto bound = cached_bound(model, fast.bound);
  const double bound_seconds = now_seconds() - tb;
  const Timed te = timed_render(model, rays, exact), tf = timed_render(model, rays, fast);
  double psnr_min = INFINITY, psnr_mean = 0, max_abs = 0;
  for (std::size_t v = 0; v < cams.size(); ++v) {
    const Tensorf a = te.r.rgb.middleRows(Index(v) * per, per), b = tf.r.rgb.middleRows(Index(v) * per, per);
    const double p = psnr(a, b);
    psnr_min = std::min(psnr_min, p);
    psnr_mean += p / double(cams.size());
    max_abs = std::max(max_abs, double((a - b).cwiseAbs().maxCoeff()));
  }
  const double rays_n = double(rays.rows());
  json j = {{"model", o.model.empty() ? "reference (geometric init)" : o.model},
            {"inv_s", model.inv_s()},
            {"background", model.has_background()},
            {"threads", current_threads()},
            {"views", o.views},
            {"size", std::to_string(o.width) + "x" + std::to_string(o.height)},
            {"bound", {{"resolution", o.bound_res}, {"seconds", bound_seconds}, {"nodes", bound->nodes()}}},
            {"fast_importance", o.fast_importance},
            {"exact", {{"seconds", te.seconds}, {"rays_per_s", rays_n / te.seconds}, {"per_ray", per_ray(te.r.stats)}}},
            {"fast", {{"seconds", tf.seconds}, {"rays_per_s", rays_n / tf.seconds}, {"per_ray", per_ray(tf.r.stats)}}},
            {"speedup", te.seconds / tf.seconds},
            {"speedup_with_bound", te.seconds / (tf.seconds + bound_seconds)},
            {"psnr_min_db", psnr_min},
            {"psnr_mean_db", psnr_mean},
            {"max_abs_colour_diff", max_abs},
            {"max_abs_depth_diff", double((te.r.depth - tf.r.depth).cwiseAbs().maxCoeff())}};
  if (!o.save.empty()) save_for_peer(o, rays, te, tf, model, j);
  if (o.colour_res > 0) j["colour_extraction"] = colour_check(model, o);
  if (o.json) {
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
  }
  std::printf("model %s, inv_s %.1f, %s background NeRF, %d threads; %d orbit views of %dx%d, fov %.2f at radius %.2f "
              "(%lld rays)\n",
              j["model"].get<std::string>().c_str(), double(model.inv_s()), model.has_background() ? "with" : "no",
              current_threads(), o.views, o.width, o.height, o.fov, o.radius, (long long)rays.rows());
  std::printf("surface bound: %d^3 nodes in %.2f s\n", o.bound_res, bound_seconds);
  if (o.fast_importance > 0)
    std::printf("fast: %d up-sampled samples (NeuS: %d) on %.1f %% of the views' rays, where the grid's render allows\n",
                o.fast_importance, RenderOptions{}.n_importance, 100 * j["fast"]["per_ray"]["fewer_samples_fraction"].get<double>());
  std::printf("fast: %.1f %% of the views' rays placed on the network's values (the grid does not settle them: a graze, a thin part)\n",
              100 * j["fast"]["per_ray"]["network_placed_fraction"].get<double>());
  std::printf("%-8s %9s %10s %14s %13s %9s %11s %12s\n", "sampler", "seconds", "rays/s", "placement sdf", "shading sdf",
              "colour", "background", "mean dropped");
  for (const char* s : {"exact", "fast"}) {
    const json& r = j[s];
    std::printf("%-8s %9.2f %10.0f %14.1f %13.1f %9.1f %11.1f %12.2e\n", s, r["seconds"].get<double>(),
                r["rays_per_s"].get<double>(), r["per_ray"]["placement_sdf"].get<double>(),
                r["per_ray"]["shading_sdf"].get<double>(), r["per_ray"]["colour"].get<double>(),
                r["per_ray"]["background"].get<double>(), r["per_ray"]["mean_dropped"].get<double>());
  }
  std::printf("fast / exact: %.2fx rays/s (%.2fx counting the bound's build); PSNR fast vs exact: min %.1f dB, mean %.1f dB "
              "over %d views; max |colour diff| %.2e, max |depth diff| %.2e\n",
              j["speedup"].get<double>(), j["speedup_with_bound"].get<double>(), psnr_min, psnr_mean, o.views, max_abs,
              j["max_abs_depth_diff"].get<double>());
  if (j.contains("colour_extraction")) {
    const json& c = j["colour_extraction"];
    if (c.contains("skipped")) {
      std::printf("coloured extraction: skipped (%s)\n", c["skipped"].get<std::string>().c_str());
    } else {
      std::printf("coloured extraction (res %d, %d cameras, %lld vertices): %lld candidate pairs, depth test agrees on "
                  "%.4f %%; vertex colours fast vs exact: mean %.3f/255, 99th percentile %.3f/255; %.1f s exact, %.1f s "
                  "fast (%.2fx)\n",
                  o.colour_res, o.colour_views, (long long)c["vertices"].get<std::int64_t>(),
                  (long long)c["candidates"].get<std::int64_t>(), 100 * c["depth_test_agreement"].get<double>(),
                  c["colour_error_mean_255"].get<double>(), c["colour_error_p99_255"].get<double>(),
                  c["seconds_exact"].get<double>(), c["seconds_fast"].get<double>(), c["speedup"].get<double>());
      const json& k = c["colour_edit_cache"];
      const json &e1 = k["colour_error_255_min_weight"], &e2 = k["colour_error_255"];
      std::printf("colour edit's cache (%lld pair rays, min weight %g): %.1f s exact; fast %.1f s (%.2fx), %lld kept "
                  "samples against exact's %lld, cached colours against exact's: mean %.3f/255, 99th percentile %.3f/255, "
                  "max %.3f/255; with the budget %g (the colour edit's default): %.1f s (%.2fx), %lld kept, mean %.3f/255, "
                  "99th percentile %.3f/255, max %.3f/255\n",
                  (long long)k["rays"].get<std::int64_t>(), double(optim::ColourEditOptions{}.min_weight),
                  k["seconds_exact"].get<double>(), k["seconds_fast_min_weight"].get<double>(),
                  k["speedup_min_weight"].get<double>(), (long long)k["kept_fast_min_weight"].get<std::int64_t>(),
                  (long long)k["kept_exact"].get<std::int64_t>(), e1["mean"].get<double>(), e1["p99"].get<double>(),
                  e1["max"].get<double>(), k["budget"].get<double>(), k["seconds_fast"].get<double>(),
                  k["speedup"].get<double>(), (long long)k["kept_fast"].get<std::int64_t>(), e2["mean"].get<double>(),
                  e2["p99"].get<double>(), e2["max"].get<double>());
      const json &grew = k["resident_growth_bytes"], &arr = k["array_bytes"];
      std::printf("  resident memory each cache left (its arrays): exact %.0f MB (%.0f MB), fast %.0f MB (%.0f MB), with the "
                  "budget %.0f MB (%.0f MB)\n",
                  grew[0].get<double>() / 1e6, arr[0].get<double>() / 1e6, grew[1].get<double>() / 1e6,
                  arr[1].get<double>() / 1e6, grew[2].get<double>() / 1e6, arr[2].get<double>() / 1e6);
      const json& ev = k["sdf_per_ray"];
      std::printf("  SDF evaluations per pair ray (placement + with gradient): exact %.1f + %.1f; fast %.1f + %.1f; "
                  "with the budget %.1f + %.1f\n",
                  ev[0]["placement"].get<double>(), ev[0]["shading"].get<double>(), ev[1]["placement"].get<double>(),
                  ev[1]["shading"].get<double>(), ev[2]["placement"].get<double>(), ev[2]["shading"].get<double>());
    }
  }
  return 0;
}

RegisterBench reg("render", "the exact and the fast sampler side by side: rays/s, PSNR, evaluations per ray, colour extraction",
                  [](CLI::App& sub, Globals& g) -> Runner {
                    auto o = std::make_shared<Opts>();
                    auto size = std::make_shared<std::string>(std::to_string(o->width) + "x" + std::to_string(o->height));
                    opt(sub, "--model", o->model, "model file or official .pth (default: the reference network at its geometric init)");
                    opt(sub, "--scale", o->scale, "the SDF network's scale of an official checkpoint").above(0);
                    opt(sub, "--inv-s", o->inv_s, "set the model's variance to this inv_s (e.g. 2000: a sharp field)").above(0);
                    opt(sub, "--orbit", o->views, "orbit views").range(1, 1000);
                    opt(sub, "--size", *size, "image size WxH or N (N x N)");
                    opt(sub, "--fov", o->fov, "horizontal field of view, radians (0.9: the unit sphere about fills the width at "
                        "radius 2.5; 0.45: the object fills it)").range(0.01, 3.0);
                    opt(sub, "--radius", o->radius, "orbit radius, NeuS units").range(0.1, 100.0);
                    opt(sub, "--elevation", o->elevation, "orbit elevation, degrees").range(-90, 90);
                    opt(sub, "--colour-res", o->colour_res, "grid resolution of the coloured-extraction check (0: skip)").range(0, 512);
                    opt(sub, "--colour-views", o->colour_views, "cameras of the coloured-extraction check").range(1, 1000);
                    opt(sub, "--bound-res", o->bound_res, "the surface bound's grid resolution").range(2, 512);
                    opt(sub, "--fast-importance", o->fast_importance, "the fast sampler's up-sampled samples on a ray whose grid render they do not change (0: NeuS's 64 on every ray); a multiple of 4").range(0, 1024);
                    opt(sub, "--save", o->save, "write rays.npy, exact.npy, fast.npy and meta.json here for "
                        "tools/bench/bench_render_torch.py (the official renderer)");
                    flag(sub, "--json", o->json, "print JSON");
                    examples(sub, {"mneu --threads 2 bench render", "mneu --threads 2 bench render --model ckpt.pth --inv-s 2000 --save peer/"});
                    return [o, size, &g] {
                      if (!parse_size(*size, o->width, o->height) || o->width > 4096 || o->height > 4096)
                        throw UsageError("--size must be WxH or N with whole numbers from 1 to 4096 (got '" + *size + "')");
                      return run(*o, g);
                    };
                  });

}  // namespace bench_render_cmd
}  // namespace mneu::cli
