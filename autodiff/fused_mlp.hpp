#pragma once
// autodiff/fused_mlp.hpp: the SDF-style MLP as one tape op, with its input gradient and an exact
// hand-derived backward (second order included).
//
// Why a fused op as well as the generic create_graph path (backward.hpp): the Eikonal loss and NeuS
// rendering need grad_x f and its derivative with respect to the weights on every step. Recorded
// double-backward makes ~15 full-batch elementwise passes per layer, each streaming the whole batch
// through memory. The fused op instead runs all layers on a chunk of 256 rows that stays in cache, in
// parallel over chunks, and derives the second-order backward by hand (equations in fused_mlp.cpp). Its
// products run on the register-blocked kernel of kernel.hpp, the weights packed once per pass (W^T for
// the layers, W for the gradients with respect to their inputs) and shared by all chunks.
// The generic path remains the reference: tests check the fused op against it and against finite
// differences, first and second order.
//
// Network (NeuS's SDFNetwork): e = embed(scale * x) (positional encoding, frequency outer, sin/cos inner),
// layer l: z_l = p_l W_l^T + b_l with p_0 = e, p_l = cat(a_{l-1}, e)/sqrt(2) for l in skip, else a_{l-1};
// a_l = softplus_beta(z_l) (PyTorch threshold semantics) for hidden layers; y = z_last with column 0
// divided by scale. Output of the op: [y, grad_x y_0] (N x (d_out + d_in)) or just y.
#include <vector>

#include <mneu/autodiff/kernel.hpp>
#include <mneu/autodiff/var.hpp>

namespace mneu::ad {

struct MlpSpec {
  int d_in = 3;
  int multires = 6;           // encoding frequencies 1, 2, ..., 2^(multires-1); 0 = raw input
  std::vector<int> dims;      // output width of each layer (last = d_out)
  std::vector<int> skip;      // layers whose input is cat(a, e) / sqrt(2)
  float beta = 100.f;         // softplus beta
  float threshold = 20.f;     // softplus threshold (on beta * z)
  float scale = 1.f;          // input multiplied by scale, output column 0 divided by it

  int enc_dim() const { return multires > 0 ? d_in * (1 + 2 * multires) : d_in; }
  int layers() const { return int(dims.size()); }
  int d_out() const { return dims.back(); }
  bool is_skip(int l) const;
  int in_dim(int l) const;
  // NeuS's reference SDF network: 39 -> 256 x 8 (skip at 4) -> 257.
  static MlpSpec neus_sdf(int hidden = 256, int n_layers = 8, int multires = 6, float scale = 1.f,
                          std::vector<int> skip = {4}, int d_out = 257);
  void check() const;  // throws Error on an inconsistent spec
};

// The fused op. W[l]: (dims[l] x in_dim(l)), b[l]: (1 x dims[l]). x: N x d_in.
template <class S>
Var<S> fused_mlp(const MlpSpec& spec, const Var<S>& x, const std::vector<Var<S>>& W,
                 const std::vector<Var<S>>& b, bool with_input_grad);

// The same network built from generic tape ops; with_input_grad uses grad(..., create_graph=true).
// The reference the fused op is tested against.
template <class S>
Var<S> composite_mlp(const MlpSpec& spec, const Var<S>& x, const std::vector<Var<S>>& W,
                     const std::vector<Var<S>>& b, bool with_input_grad);

// Positional encoding from generic ops: [x, sin(x), cos(x), sin(2x), cos(2x), ...].
template <class S>
Var<S> positional_encoding(const Var<S>& x, int multires);

// Inference: no tape; x (N x d_in) -> out (N x (d_out [+ d_in])), chunked and parallel, bit-identical
// for any thread count. W and b are plain tensors (weight norm already applied).
template <class S>
void mlp_infer(const MlpSpec& spec, const std::vector<Tensor<S>>& W, const std::vector<Tensor<S>>& b,
               const Tensor<S>& x, bool with_input_grad, Tensor<S>& out);

// The same with the weights prepared once (packed for the kernel: W^T for the layers' products and, with
// input_grad, W for the input gradient) and reused by every call. A render makes thousands of calls with
// the same weights, many of a few hundred rows, where packing each time cost about 7 % of a coloured
// extraction of the reference-size network (field/networks.hpp keeps one per parameter state). Results
// are bit-identical to the form above.
template <class S>
struct PreparedMlp {
  MlpSpec spec;
  std::vector<Tensor<S>> W, b;
  std::vector<PackedMatrix<S>> wt, w;  // w empty without input_grad
  PreparedMlp(MlpSpec spec, std::vector<Tensor<S>> W, std::vector<Tensor<S>> b, bool input_grad = true);
};
// with_input_grad needs a network prepared with input_grad (Error otherwise).
template <class S>
void mlp_infer(const PreparedMlp<S>& prepared, const Tensor<S>& x, bool with_input_grad, Tensor<S>& out);

}  // namespace mneu::ad
