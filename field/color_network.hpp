#pragma once
// field/color_network.hpp: NeuS's colour network (models/fields.py RenderingNetwork, mode "idr").
//
// input = cat([point (raw, NeuS space), embed(view_dir) (3 (1 + 2 multires_view)), normal (the raw
// gradient of the SDF network), feature]) -> lin0 .. lin{n_layers} with weight norm, ReLU between
// layers, sigmoid at the end (squeeze_out). Reference sizes: 3 + 27 + 3 + 256 = 289 -> 256 x 4 -> 3.
// Init: PyTorch's default nn.Linear init on v and b, then g = ||v_row||.
// Output channels are in the network's own order (an official checkpoint's: B, G, R); NeusModel is
// the one place that turns them into R, G, B (model.hpp).
#include <cstdint>
#include <string>
#include <vector>

#include <mneu/autodiff/kernel.hpp>
#include <mneu/autodiff/params.hpp>
#include <mneu/field/networks.hpp>

namespace mneu {

// The reference's rendering_network config block (mode idr only: d_in = 9 = point, view, normal).
struct ColorConfig {
  std::string mode = "idr";
  int d_feature = 256;
  int d_in = 9;
  int d_out = 3;
  int d_hidden = 256;
  int n_layers = 4;  // hidden layers; n_layers + 1 linear layers
  int multires_view = 4;
  bool squeeze_out = true;

  int in_dim() const { return d_in + d_feature + (3 * (1 + 2 * multires_view) - 3); }  // 289
  void check() const;
};

class ColorNetwork {
 public:
  // Registers lin{k}.bias (1 x out), lin{k}.weight_g (out x 1), lin{k}.weight_v (out x in) under prefix.
  ColorNetwork(const ColorConfig& cfg, ad::ParamStore<float>& store, const std::string& prefix);
  void init(std::uint64_t seed);

  // Training path (tape). points, view_dirs: N x 3 (usually constants); normals: N x 3, the SDF
  // network's gradient Var, so colour losses flow into the SDF network; features: N x d_feature.
  // Returns N x d_out in the network's channel order.
  ad::Var<float> forward(const ad::Var<float>& points, const ad::Var<float>& normals, const ad::Var<float>& view_dirs,
                         const ad::Var<float>& features) const;

  // Inference: no tape, chunks of kInferChunk rows in parallel, bit-identical for any thread count.
  Tensorf infer(const Tensorf& points, const Tensorf& normals, const Tensorf& view_dirs, const Tensorf& features) const;

  const ColorConfig& config() const { return cfg_; }

 private:
  ColorConfig cfg_;
  std::vector<ad::Var<float>> g_, v_, b_;
  PreparedCache<std::vector<ad::PackedMatrix<float>>> packed_;  // inference: W normalised and packed
};

}  // namespace mneu
