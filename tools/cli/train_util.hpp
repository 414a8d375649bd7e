#pragma once
// tools/cli/train_util.hpp: what `mneu train`, `mneu bench train` and `mneu demo --train` share, so that
// the three train the same model from the same settings (tests/tools/test_cli_train.cpp compares bytes).
#include <cstdint>

#include <mneu/field/dataset.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/optim/train.hpp>

namespace mneu::cli {

// The command-line training settings and their defaults (the small preset on 2 cores).
struct TrainSettings {
  long iters = 3000;
  int rays = 256, samples = 32, importance = 32, upsteps = 2;
  double lr = 1e-3;
  int scene_views = 48, scene_size = 64;  // builtin: training views and their width and height
};

inline optim::TrainOptions train_options(const TrainSettings& t, std::uint64_t seed) {
  optim::TrainOptions to;
  to.iters = t.iters;
  to.batch_rays = t.rays;
  to.lr = t.lr;
  to.seed = seed;
  to.render.n_samples = t.samples;
  to.render.n_importance = t.importance;
  to.render.up_sample_steps = t.upsteps;
  return to;
}

// The CLI's training recipe (TrainSettings) as the library's options: what `mneu train` binds.
// `mneu train` also checkpoints every 500 iterations.
inline optim::TrainOptions cli_training_options() {
  optim::TrainOptions to = train_options(TrainSettings{}, 0);
  to.checkpoint_every = 500;
  return to;
}

// The built-in scene's training views, as `mneu train builtin` renders them.
inline Dataset builtin_dataset(int views, int size, std::uint64_t seed, bool white_background = false) {
  SceneDatasetOptions so;
  so.white_background = white_background;
  return make_scene_dataset(ProceduralScene(), views, size, size, seed + 1, so);
}
inline Dataset builtin_dataset(const TrainSettings& t, std::uint64_t seed, bool white_background = false) {
  return builtin_dataset(t.scene_views, t.scene_size, seed, white_background);
}

}  // namespace mneu::cli
