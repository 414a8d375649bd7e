#pragma once
// optim/train.hpp: training a NeuS model from posed images (exp_runner.py's loop).
//
// Per iteration: one image (a fixed random permutation, renewed each epoch), `batch_rays` random pixels,
// rays by the camera's pixel convention, the training render (field/render.hpp), and the reference loss
//   L = L1(colour, masked, sum / mask_sum) + eikonal_weight * gradient_error
//       + mask_weight * BCE(clip(weight_sum, 1e-3, 1 - 1e-3), mask)      (mask term only with masks)
// Adam with linear warm-up then cosine to alpha; cos-anneal ratio min(1, iter / anneal_end).
// Deterministic: pixels and jitter are drawn from counter-based streams keyed by (seed, iteration).
#include <cstdint>
#include <functional>
#include <string>

#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>

namespace mneu::optim {

struct TrainOptions {
  long iters = 2000;
  int batch_rays = 512;
  double lr = 5e-4;
  long warm_up = -1;       // -1: iters / 60 (the reference: 5k of 300k)
  double lr_alpha = 0.05;
  long anneal_end = -1;    // -1: iters / 6 (the reference: 50k of 300k)
  float eikonal_weight = 0.1f;
  float mask_weight = 0.1f;
  bool use_mask = true;    // when the dataset has masks
  RenderOptions render;    // perturb is switched on for training; sampler fast tapes only samples that can matter
  std::uint64_t seed = 0;
  long checkpoint_every = 0;    // 0: only at the end
  std::string checkpoint_path;  // model file; its optimizer state goes to <path>.adam
  long stop_after = -1;         // stop after this iteration's checkpoint, as if killed (tests, time limits)
};

struct TrainProgress {
  long iter = 0, iters = 0;
  float loss = 0, color_loss = 0, eikonal = 0, psnr = 0;
  double lr = 0, it_per_s = 0;
  double taped_per_ray = 0;  // samples per ray on the SDF tape (fast sampler: the kept ones and the Eikonal-only ones)
};

// Trains in place from iteration `start` (0, or the resumed checkpoint's). Calls progress after each
// iteration. Returns the last iteration done.
long train(NeusModel& model, const Dataset& ds, const TrainOptions& opt,
           const std::function<void(const TrainProgress&)>& progress = {}, bool resume = false);

// PSNR of a model's renders against a dataset's images (masked pixels only when masks exist), over at
// most max_views views rendered at 1/downscale resolution.
double evaluate_psnr(const NeusModel& model, const Dataset& ds, int downscale = 1, int max_views = 1000,
                     const RenderOptions& render = {});

}  // namespace mneu::optim
