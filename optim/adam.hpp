#pragma once
// optim/adam.hpp: Adam with PyTorch's semantics (torch.optim.Adam, amsgrad off):
//   g <- g + weight_decay * p                   (L2 penalty, as PyTorch's weight_decay)
//   m <- b1 m + (1 - b1) g;  v <- b2 v + (1 - b2) g^2
//   p <- p - (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
// Parameter groups are chosen by name prefix, each with its own learning rate, or frozen. A schedule
// multiplies every group's rate by factor(step) (NeuS: linear warm-up, then cosine to alpha).
#include <functional>
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/safetensors.hpp>

namespace mneu::optim {

struct AdamOptions {
  double lr = 1e-3, beta1 = 0.9, beta2 = 0.999, eps = 1e-8, weight_decay = 0;
};

struct ParamGroup {
  std::string prefix;  // parameters whose names start with it ("" = all)
  double lr = 1e-3;
  bool frozen = false;
};

class Adam {
 public:
  // Each parameter belongs to the first group whose prefix matches; parameters matching none use
  // opt.lr. Frozen parameters are never updated (and their requires_grad is turned off).
  Adam(std::vector<ad::Var<float>> params, AdamOptions opt, std::vector<ParamGroup> groups = {});

  // One update from the parameters' accumulated grad(); parameters without a gradient are skipped
  // (their moments are not advanced, as PyTorch skips p.grad is None).
  void step();
  void zero_grad();
  // Learning-rate factor applied at step t (1-based); default 1.
  void set_schedule(std::function<double(long step)> f) { schedule_ = std::move(f); }
  long steps() const { return t_; }
  double current_lr(std::size_t param_index) const;

  // State as safetensors: "<name>.exp_avg", "<name>.exp_avg_sq" and metadata adam_step.
  SafeTensors state() const;
  void load_state(const SafeTensors& st, const std::string& file_for_errors);

 private:
  struct Slot {
    ad::Var<float> p;
    Tensor<float> m, v;
    double lr;
    bool frozen;
    long t = 0;
  };
  std::vector<Slot> slots_;
  AdamOptions opt_;
  long t_ = 0;
  std::function<double(long)> schedule_;
};

// NeuS's schedule: factor = t / warm_up for t < warm_up, then (cos(pi p) + 1)/2 * (1 - alpha) + alpha with
// p = (t - warm_up) / (end - warm_up).
std::function<double(long)> neus_schedule(long warm_up, long end, double alpha = 0.05);

}  // namespace mneu::optim
