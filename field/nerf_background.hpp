#pragma once
// field/nerf_background.hpp: the background model of NeuS's "womask" configs (models/fields.py NeRF,
// from nerf-pytorch, use_viewdirs), as NeRF++ parametrises the outside of the unit sphere.
//
// A point x (NeuS space) enters as [x / r, 1 / r] with r = max(|x|, 1) (renderer.py
// render_core_outside), encoded with `multires` frequencies (4 (1 + 2 multires) = 84 dims);
// pts_linears.0..D-1 each followed by ReLU; after pts_linears.i with i in skips the input is
// concatenated FIRST: h = cat([e, h]) (so pts_linears.5 is (84 + 256) -> 256);
// alpha = alpha_linear(h) (raw: the renderer takes density = softplus(alpha));
// h = relu(views_linears.0(cat([feature_linear(h), embed(dir)]))); rgb = sigmoid(rgb_linear(h)).
// Plain nn.Linear layers (weight (out x in), bias (1 x out), file shape [out]) with PyTorch's
// default init. rgb is in the network's channel order (B, G, R for an official checkpoint).
#include <cstdint>
#include <string>
#include <vector>

#include <mneu/autodiff/kernel.hpp>
#include <mneu/autodiff/params.hpp>
#include <mneu/field/networks.hpp>

namespace mneu {

// The reference's nerf config block (use_viewdirs = True; d_in 4 = [x/r, 1/r]).
struct NerfConfig {
  bool enabled = true;
  int D = 8;
  int W = 256;
  int d_in = 4;
  int d_in_view = 3;
  int multires = 10;
  int multires_view = 4;
  std::vector<int> skips{4};

  int input_ch() const { return d_in * (1 + 2 * multires); }             // 84
  int input_ch_view() const { return d_in_view * (1 + 2 * multires_view); }  // 27
  void check() const;
};

struct NerfOutput {
  ad::Var<float> alpha;  // N x 1, raw (density = softplus(alpha))
  ad::Var<float> rgb;    // N x 3, sigmoid, network channel order
};

// [x / r, 1 / r], r = max(|x|, 1): points N x 3 -> N x 4.
Tensorf nerf_contract(const Tensorf& points);

class NerfBackground {
 public:
  NerfBackground(const NerfConfig& cfg, ad::ParamStore<float>& store, const std::string& prefix);
  void init(std::uint64_t seed);

  // Training path: points and dirs (N x 3, NeuS space) are data, not parameters.
  NerfOutput forward(const Tensorf& points, const Tensorf& dirs) const;
  // Inference: no tape, chunked, thread-count independent. alpha N x 1 (raw), rgb N x 3 (sigmoid).
  void infer(const Tensorf& points, const Tensorf& dirs, Tensorf* alpha, Tensorf* rgb) const;

  const NerfConfig& config() const { return cfg_; }

 private:
  struct Layer {
    ad::Var<float> W, b;
  };
  NerfConfig cfg_;
  std::vector<Layer> pts_;
  Layer views_, feature_, alpha_, rgb_;
  PreparedCache<std::vector<ad::PackedMatrix<float>>> packed_;  // inference: each layer's W packed (pts_, alpha, feature, views, rgb)
  bool is_skip(int i) const;
};

}  // namespace mneu
