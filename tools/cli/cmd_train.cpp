// mneu train: fit a NeuS model to posed images (a NeRF-synthetic folder, or the built-in scene).
#include <cstdio>
#include <filesystem>

#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/optim/train.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "progress.hpp"
#include "train_util.hpp"

namespace mneu::cli {
namespace train_cmd {  // named: the CLI is a unity build

struct Opts : TrainSettings {
  std::string dataset, out, preset = "small";
  long checkpoint_every = 500;
  long stop_after = -1;
  bool resume = false, force = false, white = false;
};

Dataset load_dataset(const Opts& o, const Globals& g) {
  if (o.dataset == "builtin") return builtin_dataset(o, g.seed, o.white);
  return read_dataset(o.dataset, "train");  // NeRF-synthetic or NeuS/IDR
}

int run(const Opts& o, const Globals& g) {
  if (!o.resume) check_output(o.out, {o.dataset}, o.force);
  else if (!std::filesystem::exists(o.out + ".adam"))
    throw Error(o.out + ".adam", "", "no such file: --resume needs the checkpoint a previous run wrote (model and .adam)");
  const Dataset ds = load_dataset(o, g);
  ModelConfig cfg = ModelConfig::preset(o.preset);
  cfg.scale_mat = ds.scale_mat;
  NeusModel model(cfg, g.seed);
  optim::TrainOptions to = train_options(o, g.seed);
  to.render.white_background = o.white;
  to.checkpoint_every = o.checkpoint_every;
  to.checkpoint_path = o.out;
  to.stop_after = o.stop_after;
  Progress pr("train", o.iters, g.quiet);
  optim::TrainProgress last;
  const long done = optim::train(model, ds, to, [&](const optim::TrainProgress& p) {
    last = p;
    char d[160];
    std::snprintf(d, sizeof d, "loss %.4f psnr %.2f lr %.2e", p.loss, p.psnr, p.lr);
    pr.update(p.iter, d);
  }, o.resume);
  pr.done();
  std::printf("wrote %s (iteration %ld, last batch psnr %.2f dB)\n", o.out.c_str(), done, last.psnr);
  return 0;
}

Register reg("train", "train a NeuS model from posed images", [](CLI::App& sub, Globals& g) -> Runner {
  auto o = std::make_shared<Opts>();
  sub.add_option("dataset", o->dataset, "NeRF-synthetic or NeuS/IDR folder, or 'builtin' for the built-in procedural scene")->required();
  sub.add_option("-o,--output", o->out, "model file to write (.safetensors)")->required();
  sub.add_option("--preset", o->preset, "network sizes: small | neus")->capture_default_str();
  sub.add_option("--iters", o->iters, "iterations")->capture_default_str()->check(CLI::PositiveNumber);
  sub.add_option("--rays", o->rays, "rays per batch")->capture_default_str()->check(CLI::PositiveNumber);
  sub.add_option("--lr", o->lr, "Adam learning rate (warm-up then cosine to 5%)")->capture_default_str();
  sub.add_option("--samples", o->samples, "coarse samples per ray")->capture_default_str()->check(CLI::PositiveNumber);
  sub.add_option("--importance", o->importance, "up-sampled samples per ray")->capture_default_str();
  sub.add_option("--up-steps", o->upsteps, "up-sampling steps")->capture_default_str();
  sub.add_option("--checkpoint-every", o->checkpoint_every, "write the model every N iterations (0: at the end)")->capture_default_str();
  sub.add_option("--stop-after", o->stop_after, "stop after this iteration, writing its checkpoint (continue with --resume)")
      ->check(CLI::PositiveNumber);
  sub.add_flag("--resume", o->resume, "continue from the model file and its .adam state");
  sub.add_flag("--white", o->white, "white background");
  sub.add_flag("--force", o->force, "overwrite an existing output");
  sub.add_option("--scene-views", o->scene_views, "builtin: number of training views")->capture_default_str();
  sub.add_option("--scene-size", o->scene_size, "builtin: image width and height")->capture_default_str();
  return [o, &g] { return run(*o, g); };
});

}  // namespace train_cmd
}  // namespace mneu::cli
