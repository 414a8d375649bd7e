#pragma once
// field/sdf_network.hpp: NeuS's SDF network (models/fields.py SDFNetwork, from IDR), on mneu's tape.
//
// e = embed(scale * x); layers lin0..lin{n_layers}; a layer l in skip_in takes cat(h, e) / sqrt(2);
// softplus (beta 100, PyTorch threshold 20) after every layer but the last; y = [y0 / scale, y1..].
// sdf = y0, feature = y[1:], gradient = grad_x sdf (unnormalised; NeuS's normal).
// Parameters (weight norm over output rows, W = g v / ||v_row||), registered under `prefix`:
//   lin{k}.bias (1 x out, file shape [out]), lin{k}.weight_g (out x 1), lin{k}.weight_v (out x in).
#include <cstdint>
#include <string>
#include <vector>

#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/field/networks.hpp>
#include <mneu/autodiff/params.hpp>

namespace mneu {

// The reference's sdf_network config block; defaults are NeuS's (confs/*.conf).
struct SdfConfig {
  int d_in = 3;
  int d_out = 257;  // 1 sdf + d_out - 1 feature columns
  int d_hidden = 256;
  int n_layers = 8;  // hidden layers; n_layers + 1 linear layers
  std::vector<int> skip_in{4};
  int multires = 6;
  float bias = 0.5f;   // geometric init: the initial sphere's radius parameter
  float scale = 1.f;   // input x scale, output sdf / scale (3.0 in some reference configs)
  bool geometric_init = true;
  bool inside_outside = false;

  int d_feature() const { return d_out - 1; }
  ad::MlpSpec spec() const;  // the fused op's network: widths, skips, softplus beta 100, threshold 20
  void check() const;        // throws Error on an inconsistent config
};

// Taped outputs for N points.
struct SdfOutput {
  ad::Var<float> sdf;       // N x 1
  ad::Var<float> feature;   // N x d_feature
  ad::Var<float> gradient;  // N x 3, grad_x sdf (undefined unless asked for)
};

class SdfNetwork {
 public:
  // Registers the parameters (zero) in `store` under prefix ("sdf.").
  SdfNetwork(const SdfConfig& cfg, ad::ParamStore<float>& store, const std::string& prefix);

  // NeuS's geometric init (NEUS.md) on v, then g = ||v_row||; PyTorch's default init if
  // geometric_init is off. Deterministic in (seed, parameter name).
  void init(std::uint64_t seed);

  // Training: W_l = weight_norm(g_l, v_l) on the tape, then one fused_mlp op, so losses on sdf,
  // feature and gradient (second order) reach g, v and b exactly. x: N x 3 (NeuS space). Without
  // with_feature the last layer is cut to its sdf row on the tape (feature undefined): a 257-wide layer
  // becomes 1-wide in the forward and in both backward products, and the sdf and gradient are those of
  // the full path up to the last bit.
  SdfOutput forward(const ad::Var<float>& x, bool with_gradient, bool with_feature = true) const;

  // Inference: no tape; W normalised and packed once per parameter state (PreparedCache); rows in blocks of 65536 (memory O(block x width)),
  // each block chunked and parallel inside mlp_infer. Outputs that are null are not computed; without
  // `feature` the last layer is cut to its sdf row (values may then differ from the full path in the
  // last bit). sdf: N x 1, gradient: N x 3, feature: N x d_feature.
  void infer(const Tensorf& x, Tensorf* sdf, Tensorf* gradient, Tensorf* feature) const;

  const SdfConfig& config() const { return cfg_; }
  const ad::MlpSpec& spec() const { return spec_; }
  int layers() const { return spec_.layers(); }

 private:
  SdfConfig cfg_;
  ad::MlpSpec spec_;
  std::vector<ad::Var<float>> g_, v_, b_;
  PreparedCache<ad::PreparedMlp<float>> full_, sdf_only_;  // with the feature rows; the sdf row alone
};

}  // namespace mneu
