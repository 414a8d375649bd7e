#include <mneu/optim/train.hpp>

#include <algorithm>
#include <cmath>
#include <numeric>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/numerics.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/random.hpp>
#include <mneu/core/safetensors.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/optim/adam.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

std::uint64_t mix(std::uint64_t a, std::uint64_t b) { return splitmix64_mix(a * kSplitmixGamma + b + 0x632BE59BD9B4E019ull); }

// The image of iteration t: a permutation of the views per epoch, from (seed, epoch).
int image_of(long t, std::size_t n, std::uint64_t seed) {
  const long epoch = t / long(n), k = t % long(n);
  std::vector<int> perm(n);
  std::iota(perm.begin(), perm.end(), 0);
  for (std::size_t i = n; i > 1; --i) std::swap(perm[i - 1], perm[mix(mix(seed, 0xE9), epoch * 1000003 + i) % i]);
  return perm[k];
}

float pixel(const Image8& im, int x, int y, int c) { return float(im.at(x, y, std::min(c, im.channels - 1))) / 255.f; }

void check_dataset(const Dataset& ds) {
  if (ds.cameras.empty()) throw Error("train: the dataset has no images");
  if (ds.images.size() != ds.cameras.size()) throw Error("train: cameras and images differ in number");
  for (std::size_t i = 0; i < ds.images.size(); ++i)
    if (ds.images[i].width != ds.cameras[i].width || ds.images[i].height != ds.cameras[i].height)
      throw Error(ds.names.size() > i ? ds.names[i] : "image " + std::to_string(i), "",
                  "image size differs from its camera's");
}

std::string adam_path(const std::string& model_path) { return model_path + ".adam"; }

// The optimizer-state file also holds the parameters ("param.<name>"), so that it alone is a consistent
// checkpoint: a run killed between the two renames resumes from it, whatever the model file holds.
const std::string kParamPrefix = "param.";

void save_checkpoint(const NeusModel& model, const Adam& adam, long iter, const std::string& path) {
  SafeTensors st = adam.state();
  st.metadata["iter"] = std::to_string(iter);
  for (const auto& p : model.params().all())
    st.tensors[kParamPrefix + p.name()] = st_from_f32(p.value().data(), {p.rows(), p.cols()});
  // The optimizer state first, the model last: a model file never names a later state than exists.
  write_safetensors(adam_path(path), st);
  save_model(model, path);
}

// Divergence watch: a loss above kBlowUp x the median of the last kWindow losses (once kMinHistory are
// known) stops the run, as a NaN or Inf does.
constexpr double kBlowUp = 1e3;
constexpr std::size_t kWindow = 100, kMinHistory = 20;

struct LossWatch {
  std::vector<float> recent;  // the last kWindow finite losses, oldest first
  double median() const {
    std::vector<float> v = recent;
    std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
    return v[v.size() / 2];
  }
  void push(float loss) {
    if (recent.size() == kWindow) recent.erase(recent.begin());
    recent.push_back(loss);
  }
};

// Named parameters whose value (or gradient) holds NaN or Inf, with their ranges.
std::string nonfinite_report(const NeusModel& model, bool grads) {
  std::string r;
  int n = 0;
  for (const auto& p : model.params().all()) {
    const Tensorf* t = grads ? (p.grad().defined() ? &p.grad().value() : nullptr) : &p.value();
    if (!t || t->allFinite()) continue;
    if (n++ < 12) r += (r.empty() ? "" : "; ") + p.name() + " " + ad::describe_tensor(*t);
  }
  if (n > 12) r += "; and " + std::to_string(n - 12) + " more";
  return r;
}

// Resumes from opt.checkpoint_path: parameters (from its optimizer-state file, or from the model file for
// an older checkpoint) and Adam's state. Returns the iteration to go on from.
long resume_checkpoint(NeusModel& model, Adam& adam, const TrainOptions& opt) {
  if (opt.checkpoint_path.empty()) throw Error("train: --resume needs a checkpoint path");
  const std::string ap = adam_path(opt.checkpoint_path);
  const SafeTensors st = read_safetensors(ap);
  if (st.tensors.count(kParamPrefix + model.params().all().front().name())) {
    for (auto& p : model.params().all()) {
      auto t = st.tensors.find(kParamPrefix + p.name());
      if (t == st.tensors.end()) throw Error(ap, "tensor '" + kParamPrefix + p.name() + "'", "missing");
      const auto vals = t->second.as_f32();
      if (std::int64_t(vals.size()) != p.value().size())
        throw Error(ap, "tensor '" + kParamPrefix + p.name() + "'",
                    "has " + std::to_string(vals.size()) + " values, expected " + std::to_string(p.value().size()));
      std::copy(vals.begin(), vals.end(), p.node->value.data());
    }
  } else {  // an older checkpoint: parameters from the model file
    NeusModel saved = load_model(opt.checkpoint_path);
    for (const auto& p : saved.params().all()) model.params().at(p.name()).node->value = p.value();
  }
  adam.load_state(st, ap);
  auto itv = st.metadata.find("iter");
  if (itv == st.metadata.end()) throw Error(ap, "metadata", "missing iter");
  long start = 0;
  try {
    start = std::stol(itv->second);
  } catch (const std::exception&) {
    throw Error(ap, "metadata 'iter'", "'" + itv->second + "' is not an iteration number");
  }
  if (start < 0) throw Error(ap, "metadata 'iter'", "negative iteration " + itv->second);
  return start;
}

// Every stop for bad numerics ends here: the report, the iteration, and which checkpoint is kept.
struct StopReport {
  const std::string& checkpoint_path;
  long last_saved;  // iteration of the checkpoint on disk written by this run or resumed; -1: none
  std::string operator()(long at, const std::string& what) const {
    std::string kept;
    if (checkpoint_path.empty()) kept = "no checkpoint path was given, nothing written";
    else if (last_saved >= 0)
      kept = "kept the last good checkpoint " + checkpoint_path + " (iteration " + std::to_string(last_saved) + ")";
    else kept = "no checkpoint was written yet; " + checkpoint_path + " is left as it was";
    return "train: stopped at iteration " + std::to_string(at) + ": " + what + "; " + kept;
  }
};

// One iteration's rays: batch_rays pixels of one view, drawn from (seed, iteration).
struct RayBatch {
  Tensorf rays, rgb, mask;  // #rays x 6 (origin, direction), x 3, x 1
};

RayBatch draw_rays(const Dataset& ds, int img, const TrainOptions& opt, long it, bool use_mask) {
  const Camera& cam = ds.cameras[img];
  const Image8& im = ds.images[img];
  std::uint64_t s = mix(opt.seed, std::uint64_t(it));
  RayBatch b{Tensorf(opt.batch_rays, 6), Tensorf(opt.batch_rays, 3), Tensorf(opt.batch_rays, 1)};
  for (int r = 0; r < opt.batch_rays; ++r) {
    s = mix(s, 0x51);
    const int px = int(s % std::uint64_t(cam.width));
    const int py = int((s >> 32) % std::uint64_t(cam.height));
    const Ray ray = cam.ray(px, py);
    b.rays.row(r) << float(ray.origin.x()), float(ray.origin.y()), float(ray.origin.z()), float(ray.dir.x()),
        float(ray.dir.y()), float(ray.dir.z());
    for (int c = 0; c < 3; ++c) b.rgb(r, c) = pixel(im, px, py, c);
    b.mask(r, 0) = use_mask ? (ds.masks[img].at(px, py, 0) > 127 ? 1.f : 0.f) : 1.f;
  }
  return b;
}

// NeuS's loss: masked L1 colour + eikonal_weight x eikonal (+ mask_weight x BCE of the opacity).
struct TrainLoss {
  ad::Var<float> loss, color_loss, err;
  float mask_sum = 0;
};

TrainLoss neus_loss(const TrainRender& tr, const RayBatch& b, const TrainOptions& opt, bool use_mask) {
  using namespace ad;
  TrainLoss l;
  l.mask_sum = b.mask.sum() + 1e-5f;
  const Var<float> M = constant(b.mask);
  l.err = mul(sub(tr.rgb, constant(b.rgb)), M);
  l.color_loss = scale(sum(abs(l.err)), 1.f / l.mask_sum);
  l.loss = add(l.color_loss, scale(tr.eikonal, opt.eikonal_weight));
  if (use_mask) {
    const Var<float> w = clamp(tr.weight_sum, 1e-3f, 1.f - 1e-3f);
    // BCE = -mean(m log w + (1 - m) log(1 - w))
    const Var<float> bce = neg(mean(add(mul(M, log(w)), mul(constant(Tensorf((1.f - b.mask.array()).matrix())),
                                                             log(add_scalar(neg(w), 1.f))))));
    l.loss = add(l.loss, scale(bce, opt.mask_weight));
  }
  return l;
}

// Throws (through stop) when the loss is not finite or has diverged from the recent median.
void check_loss(float lv, const TrainLoss& l, const TrainRender& tr, const NeusModel& model, const LossWatch& watch,
                const StopReport& stop, long it) {
  if (!std::isfinite(lv)) {
    std::string what = "the loss is " + std::string(std::isnan(lv) ? "NaN" : "Inf") + " (colour " +
                       std::to_string(l.color_loss.item()) + ", eikonal " + std::to_string(tr.eikonal.item()) + ")";
    const std::string bad = nonfinite_report(model, false);
    what += bad.empty() ? "; every parameter is finite" : "; non-finite parameters: " + bad;
    if (!ad::numerics_checked()) what += "; rerun with --check-numerics to name the first op that produced it";
    throw Error(stop(it, what));
  }
  if (watch.recent.size() >= kMinHistory) {
    const double med = watch.median();
    if (med > 0 && double(lv) > kBlowUp * med)
      throw Error(stop(it, "the loss diverged: " + std::to_string(lv) + " is more than " + std::to_string(int(kBlowUp)) +
                               " x the median " + std::to_string(med) + " of the last " +
                               std::to_string(watch.recent.size()) + " iterations"));
  }
}

TrainProgress progress_of(const TrainLoss& l, const TrainRender& tr, const Adam& adam, long it, long start,
                          long iters, double t0) {
  TrainProgress p;
  p.iter = it + 1;
  p.iters = iters;
  p.loss = l.loss.item();
  p.color_loss = l.color_loss.item();
  p.eikonal = tr.eikonal.item();
  const float mse = l.err.value().squaredNorm() / (l.mask_sum * 3.f);
  p.psnr = 20.f * std::log10(1.f / std::sqrt(std::max(mse, 1e-12f)));
  p.lr = adam.current_lr(0);
  p.it_per_s = double(it + 1 - start) / (now_seconds() - t0);
  p.taped_per_ray = double(tr.taped_sdf + tr.taped_eikonal) / double(std::max<Eigen::Index>(1, tr.rgb.value().rows()));
  return p;
}

}  // namespace

long train(NeusModel& model, const Dataset& ds, const TrainOptions& opt,
           const std::function<void(const TrainProgress&)>& progress, bool resume) {
  using namespace ad;
  check_dataset(ds);
  if (opt.iters <= 0) throw Error("train: iters must be positive");
  const long warm = opt.warm_up >= 0 ? opt.warm_up : std::max<long>(1, opt.iters / 60);
  const long anneal = opt.anneal_end >= 0 ? opt.anneal_end : std::max<long>(1, opt.iters / 6);
  const bool use_mask = opt.use_mask && !ds.masks.empty();
  Adam adam(model.params().all(), AdamOptions{.lr = opt.lr});
  adam.set_schedule(neus_schedule(warm, opt.iters, opt.lr_alpha));
  const long start = resume ? resume_checkpoint(model, adam, opt) : 0;
  StopReport stop{opt.checkpoint_path, resume ? start : -1};
  LossWatch watch;
  RenderOptions ro = opt.render;
  ro.perturb = true;
  const double t0 = now_seconds();
  long it = start;
  try {
    for (; it < opt.iters; ++it) {
      const int img = image_of(it, ds.images.size(), opt.seed);
      const RayBatch batch = draw_rays(ds, img, opt, it, use_mask);
      ro.cos_anneal_ratio = float(std::min(1.0, double(it) / double(anneal)));
      adam.zero_grad();
      const TrainRender tr = render_rays_train(model, batch.rays, ro, mix(opt.seed, std::uint64_t(it) + 7));
      const TrainLoss l = neus_loss(tr, batch, opt, use_mask);
      const float lv = l.loss.item();
      check_loss(lv, l, tr, model, watch, stop, it);
      watch.push(lv);
      backward(l.loss);
      if (const std::string bad = nonfinite_report(model, true); !bad.empty())
        throw Error(stop(it, "non-finite gradients (loss " + std::to_string(lv) + "): " + bad +
                                 (ad::numerics_checked() ? "" : "; rerun with --check-numerics to name the first op")));
      adam.step();
      if (const std::string bad = nonfinite_report(model, false); !bad.empty())
        throw Error(stop(it, "the Adam step made parameters non-finite: " + bad));
      if (progress) progress(progress_of(l, tr, adam, it, start, opt.iters, t0));
      if (!opt.checkpoint_path.empty() && opt.checkpoint_every > 0 && (it + 1) % opt.checkpoint_every == 0 &&
          it + 1 < opt.iters) {
        save_checkpoint(model, adam, it + 1, opt.checkpoint_path);
        stop.last_saved = it + 1;
      }
      if (opt.stop_after > 0 && it + 1 >= opt.stop_after) {
        // Stopping early always leaves a checkpoint of this iteration to resume from.
        if (!opt.checkpoint_path.empty() && stop.last_saved != it + 1)
          save_checkpoint(model, adam, it + 1, opt.checkpoint_path);
        return it + 1;
      }
    }
  } catch (const ad::NumericsError& e) {
    // --check-numerics: the first op producing NaN/Inf, named by the tape.
    throw Error(stop(it, e.what()));
  }
  if (!opt.checkpoint_path.empty()) {
    if (const std::string bad = nonfinite_report(model, false); !bad.empty())
      throw Error(stop(it, "non-finite parameters at the end: " + bad));
    save_checkpoint(model, adam, it, opt.checkpoint_path);
  }
  return it;
}

double evaluate_psnr(const NeusModel& model, const Dataset& ds, int downscale, int max_views, const RenderOptions& ro) {
  check_dataset(ds);
  double se = 0, n = 0;
  const int views = std::min<int>(max_views, int(ds.cameras.size()));
  for (int v = 0; v < views; ++v) {
    const Camera& cam = ds.cameras[v];
    std::vector<std::pair<int, int>> px;
    for (int y = 0; y < cam.height; y += downscale)
      for (int x = 0; x < cam.width; x += downscale)
        if (ds.masks.empty() || ds.masks[v].at(x, y, 0) > 127) px.push_back({x, y});
    Tensorf rays(Index(px.size()), 6);
    for (std::size_t i = 0; i < px.size(); ++i) {
      const Ray r = cam.ray(px[i].first, px[i].second);
      rays.row(Index(i)) << float(r.origin.x()), float(r.origin.y()), float(r.origin.z()), float(r.dir.x()),
          float(r.dir.y()), float(r.dir.z());
    }
    if (px.empty()) continue;
    const RenderResult rr = render_rays(model, rays, ro);
    for (std::size_t i = 0; i < px.size(); ++i)
      for (int c = 0; c < 3; ++c) {
        const double d = double(rr.rgb(Index(i), c)) - pixel(ds.images[v], px[i].first, px[i].second, c);
        se += d * d;
        n += 1;
      }
  }
  if (n == 0) throw Error("evaluate: no pixels to compare");
  return 10.0 * std::log10(1.0 / (se / n));
}

}  // namespace mneu::optim
