// mneu train: fit a NeuS model to posed images (a NeRF-synthetic or NeuS/IDR folder, or the built-in scene).
#include <cstdio>
#include <filesystem>

#include <nlohmann/json.hpp>

#include <mneu/core/sysinfo.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/optim/train.hpp>
#include "bind.hpp"
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "progress.hpp"
#include "train_util.hpp"

namespace mneu::cli {
namespace train_cmd {  // named: the CLI is a unity build

struct Opts {
  std::string dataset, out, preset = "small";
  optim::TrainOptions to = cli_training_options();
  int scene_views = TrainSettings{}.scene_views, scene_size = TrainSettings{}.scene_size;
  bool resume = false, force = false, json = false;
};

Dataset load_dataset(const Opts& o, const Globals& g) {
  if (o.dataset == "builtin") return builtin_dataset(o.scene_views, o.scene_size, g.seed, o.to.render.white_background);
  return read_dataset(o.dataset, "train");  // NeRF-synthetic or NeuS/IDR
}

int run(const Opts& o, const Globals& g) {
  check_render(o.to.render);
  Outputs outs({o.dataset}, o.force || o.resume);
  outs.file(o.out, OutKind::Model);
  // The optimizer state beside it: without its model (checked above) an old one is of no use, so only a
  // folder in the way stops the run.
  if (std::filesystem::is_directory(o.out + ".adam")) throw Error(o.out + ".adam", "", "is a folder, expected a file name");
  if (o.resume && !std::filesystem::exists(o.out + ".adam"))
    throw Error(o.out + ".adam", "", "no such file: --resume needs the checkpoint a previous run wrote (model and .adam)");
  const Dataset ds = load_dataset(o, g);  // every image read and checked before training
  outs.create_folders();
  ModelConfig cfg = ModelConfig::preset(o.preset);
  cfg.scale_mat = ds.scale_mat;
  NeusModel model(cfg, g.seed);
  optim::TrainOptions to = o.to;
  to.seed = g.seed;
  to.checkpoint_path = o.out;
  const double t0 = now_seconds();
  Progress pr("train", to.iters, g.quiet);
  optim::TrainProgress last;
  const long done = optim::train(model, ds, to, [&](const optim::TrainProgress& p) {
    last = p;
    char d[160];
    std::snprintf(d, sizeof d, "loss %.4f psnr %.2f lr %.2e", p.loss, p.psnr, p.lr);
    pr.update(p.iter, d);
  }, o.resume);
  pr.done();
  if (o.json) {
    const nlohmann::json j{{"output", o.out}, {"optimizer_state", o.out + ".adam"}, {"dataset", o.dataset},
                           {"images", ds.images.size()}, {"preset", o.preset}, {"iteration", done},
                           {"last_batch_psnr", last.psnr}, {"last_loss", last.loss}, {"seconds", now_seconds() - t0}};
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    std::printf("wrote %s (iteration %ld, last batch psnr %.2f dB)\n", o.out.c_str(), done, last.psnr);
  }
  return 0;
}

Register reg("train", "train a NeuS model from posed images", [](CLI::App& sub, Globals& g) -> Runner {
  auto o = std::make_shared<Opts>();
  opt(sub, "dataset", o->dataset, "NeRF-synthetic or NeuS/IDR folder, or 'builtin' for the built-in procedural scene").required();
  opt(sub, "-o,--output", o->out, "model file to write (.safetensors; its Adam state goes beside it, .adam)").required();
  opt(sub, "--preset", o->preset, "network sizes: small (SDF 4 x 64, colour 2 x 64, no background) or neus (NeuS's 8 x 256)")
      .choices({{"small"}, {"neus"}});
  bind_train(sub, o->to);
  flag(sub, "--resume", o->resume, "continue from the model file and its .adam state");
  flag(sub, "--force", o->force, "overwrite an existing output");
  flag(sub, "--json", o->json, "print what was written as one JSON object");
  opt(sub, "--scene-views", o->scene_views, "builtin: number of training views").min(1).group("Built-in scene");
  opt(sub, "--scene-size", o->scene_size, "builtin: image width and height").min(1).group("Built-in scene");
  examples(sub, {"mneu train builtin -o model.safetensors --iters 8000 --lr 4e-3     # the demo's model",
                 "mneu train data/case -o case.safetensors --preset neus --iters 300000 --lr 5e-4 --batch-rays 512 "
                 "--samples 64 --importance 64 --up-steps 4 --checkpoint-every 5000",
                 "mneu train data/case -o case.safetensors --resume    # after a stop or a kill"});
  return [o, &g] { return run(*o, g); };
});

}  // namespace train_cmd
}  // namespace mneu::cli
