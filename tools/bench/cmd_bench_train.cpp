// mneu bench train: train a NeuS model on the built-in scene and report held-out PSNR against wall time.
//
// Training views: make_scene_dataset(views, size, seed + 1) exactly as `mneu train builtin` makes them
// (so a model written with -o is the one `mneu train builtin` with the same options writes). Held-out
// views: a turntable at 30 degrees elevation (write_scene_dataset's test split convention), none of them a
// training view. Two PSNRs per evaluation: masked (object pixels only, the stricter figure) and full
// image (background pixels included, the usual NeRF-synthetic figure).
#include <cmath>
#include <cstdio>
#include <memory>

#include <nlohmann/json.hpp>

#include <mneu/core/sysinfo.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/optim/train.hpp>
#include "../cli/bind.hpp"
#include "../cli/common.hpp"
#include "../cli/io_util.hpp"
#include "../cli/options.hpp"
#include "../cli/train_util.hpp"

namespace mneu::cli {
namespace bench_train_cmd {  // named: the CLI is a unity build

struct Opts {
  optim::TrainOptions to = cli_training_options();  // `mneu train`'s recipe
  int scene_views = TrainSettings{}.scene_views, scene_size = TrainSettings{}.scene_size;
  std::string preset = "small", out;
  int eval_views = 8, eval_every = 500;
  bool json = false, force = false;
};

Dataset held_out(int views, int size, std::uint64_t seed) {
  // A 30-degree turntable at the training distance and fov, its azimuths offset from any regular step.
  const SceneDatasetOptions so;
  const double az0 = 21.0 + 5.7 * double(seed % 7) + 180.0 / views;
  return make_scene_dataset(ProceduralScene(), orbit_cameras(views, so.radius, 30.0, size, size, so.fov_x, az0), so);
}

int run(const Opts& o, const Globals& g) {
  check_render(o.to.render);
  Outputs outs({}, o.force);
  if (!o.out.empty()) outs.file(o.out, OutKind::Model);
  outs.create_folders();
  const ProceduralScene scene;
  const Dataset ds = builtin_dataset(o.scene_views, o.scene_size, g.seed, o.to.render.white_background);
  const Dataset eval = held_out(o.eval_views, o.scene_size, g.seed);
  Dataset eval_full = eval;
  eval_full.masks.clear();
  ModelConfig cfg = ModelConfig::preset(o.preset);
  cfg.scale_mat = ds.scale_mat;
  NeusModel model(cfg, g.seed);
  optim::TrainOptions to = o.to;
  to.seed = g.seed;
  to.checkpoint_every = 0;
  RenderOptions ro = to.render;
  ro.perturb = false;
  nlohmann::json rows = nlohmann::json::array();
  double t_train = 0, t_last = now_seconds();
  if (!o.json)
    std::printf("bench train: preset %s, %d views %dx%d, %d rays, %d+%d samples, sampler %s, lr %.1e; held-out %d "
                "views\n%8s %10s %10s %12s %12s %12s\n",
                o.preset.c_str(), o.scene_views, o.scene_size, o.scene_size, to.batch_rays, to.render.n_samples,
                to.render.n_importance, to.render.sampler == Sampler::fast ? "fast" : "exact", to.lr, o.eval_views,
                "iter", "train_s", "batch_dB", "masked_dB", "full_dB", "taped/ray");
  float batch_psnr = 0;
  double taped_sum = 0;  // taped SDF samples per ray, summed over the iterations since the last evaluation
  long taped_iters = 0;
  auto evaluate = [&](long it) {
    const double m = optim::evaluate_psnr(model, eval, 1, 1000, ro);
    const double f = optim::evaluate_psnr(model, eval_full, 1, 1000, ro);
    const double taped = taped_sum / double(std::max(1L, taped_iters));
    rows.push_back({{"iter", it}, {"train_s", t_train}, {"batch_psnr", batch_psnr}, {"masked_psnr", m},
                    {"full_psnr", f}, {"taped_per_ray", taped}});
    if (!o.json) std::printf("%8ld %10.1f %10.2f %12.2f %12.2f %12.1f\n", it, t_train, batch_psnr, m, f, taped);
    std::fflush(stdout);
    taped_sum = 0;
    taped_iters = 0;
  };
  optim::train(model, ds, to, [&](const optim::TrainProgress& p) {
    const double now = now_seconds();
    t_train += now - t_last;
    batch_psnr = p.psnr;
    taped_sum += p.taped_per_ray;
    ++taped_iters;
    if (p.iter % o.eval_every == 0 || p.iter == to.iters) evaluate(p.iter);
    t_last = now_seconds();  // evaluation time is not training time
  });
  if (!o.out.empty()) save_model(model, o.out);
  nlohmann::json j = {{"preset", o.preset}, {"iters", to.iters}, {"rays", to.batch_rays}, {"lr", to.lr},
                      {"sampler", to.render.sampler == Sampler::fast ? "fast" : "exact"},
                      {"views", o.scene_views}, {"size", o.scene_size}, {"rows", rows},
                      {"peak_rss_mb", double(peak_rss_bytes()) / 1048576.0}};
  if (o.json) std::printf("%s\n", j.dump(2).c_str());
  else std::printf("peak RSS %.0f MB%s%s\n", double(peak_rss_bytes()) / 1048576.0,
                   o.out.empty() ? "" : ", wrote ", o.out.c_str());
  return 0;
}

RegisterBench reg("train", "train the small preset on the built-in scene: held-out PSNR against wall time",
                  [](CLI::App& sub, Globals& g) -> Runner {
                    auto o = std::make_shared<Opts>();
                    opt(sub, "--preset", o->preset, "network sizes").choices({{"small"}, {"neus"}});
                    bind_train(sub, o->to, false);
                    opt(sub, "--scene-views", o->scene_views, "training views").min(1).group("Built-in scene");
                    opt(sub, "--scene-size", o->scene_size, "image width and height").min(1).group("Built-in scene");
                    opt(sub, "--eval-views", o->eval_views, "held-out views").min(1);
                    opt(sub, "--eval-every", o->eval_every, "iterations between evaluations").min(1);
                    opt(sub, "-o,--output", o->out, "also write the trained model (.safetensors)");
                    flag(sub, "--force", o->force, "overwrite an existing output");
                    flag(sub, "--json", o->json, "print JSON");
                    examples(sub, {"mneu --threads 2 bench train --iters 8000 --lr 4e-3 --eval-every 1000",
                                   "mneu --threads 1 bench train --sampler exact --eval-every 500"});
                    return [o, &g]() { return run(*o, g); };
                  });

}  // namespace bench_train_cmd
}  // namespace mneu::cli
