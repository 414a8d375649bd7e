// field/sdf_network.cpp: NeuS's SDF network (see sdf_network.hpp).
#include <mneu/field/sdf_network.hpp>

#include <algorithm>
#include <cmath>
#include <numbers>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/field/networks.hpp>

namespace mneu {

using Eigen::Index;

ad::MlpSpec SdfConfig::spec() const {
  ad::MlpSpec s = ad::MlpSpec::neus_sdf(d_hidden, n_layers, multires, scale, skip_in, d_out);
  s.d_in = d_in;
  s.beta = 100.f;
  s.threshold = 20.f;
  return s;
}

void SdfConfig::check() const {
  auto bad = [](const std::string& what) { throw Error("model config", "sdf", what); };
  if (d_in != 3) bad("d_in must be 3 (points), got " + std::to_string(d_in));
  if (d_out < 1) bad("d_out must be >= 1, got " + std::to_string(d_out));
  if (n_layers < 1) bad("n_layers must be >= 1, got " + std::to_string(n_layers));
  if (multires < 0 || multires > 30) bad("multires must be in [0, 30], got " + std::to_string(multires));
  if (!(scale > 0.f) || !std::isfinite(scale)) bad("scale must be a positive number");
  const int enc = encoded_dim(d_in, multires);
  for (int s : skip_in) {
    if (s < 1 || s > n_layers) bad("skip_in layer " + std::to_string(s) + " outside [1, n_layers]");
    if (d_hidden - enc < 1) bad("d_hidden " + std::to_string(d_hidden) + " leaves no room for the skip input (" +
                                std::to_string(enc) + " wide)");
  }
  if (d_hidden < 1) bad("d_hidden must be >= 1");
}

SdfNetwork::SdfNetwork(const SdfConfig& cfg, ad::ParamStore<float>& store, const std::string& prefix)
    : cfg_(cfg), spec_(cfg.spec()) {
  cfg_.check();
  spec_.check();
  for (int l = 0; l < spec_.layers(); ++l) {
    const std::string p = prefix + "lin" + std::to_string(l) + ".";
    const Index out = spec_.dims[l], in = spec_.in_dim(l);
    // The order of PyTorch's state dict: bias, weight_g, weight_v.
    b_.push_back(store.add(p + "bias", Tensorf::Zero(1, out)));
    g_.push_back(store.add(p + "weight_g", Tensorf::Zero(out, 1)));
    v_.push_back(store.add(p + "weight_v", Tensorf::Zero(out, in)));
  }
}

void SdfNetwork::init(std::uint64_t seed) {
  const int L = spec_.layers();
  const Index enc = spec_.enc_dim();
  for (int l = 0; l < L; ++l) {
    Tensorf& v = v_[l].mutable_value();
    Tensorf& b = b_[l].mutable_value();
    const Index out = v.rows(), in = v.cols();
    if (!cfg_.geometric_init) {
      torch_linear_init(seed, v_[l].name(), v, b_[l].name(), b);
    } else {
      // fields.py: the branches in this order, each with the layer's own out_dim (NEUS.md).
      InitRng rng(seed, v_[l].name());
      auto normal = [&](double mean, double sd) { return float(mean + sd * rng.normal()); };
      const double sd = std::sqrt(2.0) / std::sqrt(double(out));
      if (l == L - 1) {
        const double mean = std::sqrt(std::numbers::pi) / std::sqrt(double(in)) * (cfg_.inside_outside ? -1.0 : 1.0);
        for (Index i = 0; i < v.size(); ++i) v.data()[i] = normal(mean, 1e-4);
        b.setConstant(cfg_.inside_outside ? cfg_.bias : -cfg_.bias);
      } else if (cfg_.multires > 0 && l == 0) {
        v.setZero();
        for (Index r = 0; r < out; ++r)
          for (Index c = 0; c < 3; ++c) v(r, c) = normal(0.0, sd);
        b.setZero();
      } else if (cfg_.multires > 0 && spec_.is_skip(l)) {
        for (Index i = 0; i < v.size(); ++i) v.data()[i] = normal(0.0, sd);
        v.rightCols(enc - 3).setZero();  // the encoding's sin/cos columns of cat(h, e)
        b.setZero();
      } else {
        for (Index i = 0; i < v.size(); ++i) v.data()[i] = normal(0.0, sd);
        b.setZero();
      }
    }
    g_[l].mutable_value() = row_norms(v);  // nn.utils.weight_norm: g = ||v_row|| at wrap time
  }
}

SdfOutput SdfNetwork::forward(const ad::Var<float>& x, bool with_gradient, bool with_feature) const {
  check_matrix(x.value(), -1, 3, "sdf network input");
  std::vector<ad::Var<float>> W, b = b_;
  ad::MlpSpec sp = spec_;
  const std::size_t last = v_.size() - 1;
  for (std::size_t l = 0; l < last; ++l) W.push_back(ad::weight_norm(g_[l], v_[l]));
  if (with_feature || sp.d_out() == 1) {
    W.push_back(ad::weight_norm(g_[last], v_[last]));
  } else {  // the sdf row alone: weight norm is per row, so row 0 of weight_norm(g, v) is weight_norm(g_0, v_0)
    const std::vector<Index> row0{0};
    W.push_back(ad::weight_norm(ad::gather_rows(g_[last], row0), ad::gather_rows(v_[last], row0)));
    b.back() = ad::slice_cols(b_[last], 0, 1);
    sp.dims.back() = 1;
  }
  const ad::Var<float> y = ad::fused_mlp(sp, x, W, b, with_gradient);
  const Index d_out = sp.d_out();
  SdfOutput o;
  o.sdf = ad::slice_cols(y, 0, 1);
  if (d_out > 1) o.feature = ad::slice_cols(y, 1, d_out - 1);
  if (with_gradient) o.gradient = ad::slice_cols(y, d_out, 3);
  return o;
}

void SdfNetwork::infer(const Tensorf& x, Tensorf* sdf, Tensorf* gradient, Tensorf* feature) const {
  check_matrix(x, -1, 3, "sdf network input");
  const bool want_feature = feature && spec_.d_out() > 1;
  const auto prepared = (want_feature ? full_ : sdf_only_).get(values_of({&g_, &v_, &b_}), [&] {
    std::vector<Tensorf> W = weight_norm_values(g_, v_);
    std::vector<Tensorf> b;
    for (const auto& v : b_) b.push_back(v.value());
    ad::MlpSpec sp = spec_;
    if (!want_feature) {  // only the sdf row of the last layer is needed
      sp.dims.back() = 1;
      W.back() = Tensorf(W.back().topRows(1));
      b.back() = Tensorf(b.back().leftCols(1));
    }
    return ad::PreparedMlp<float>(sp, std::move(W), std::move(b));
  });
  const bool with_grad = gradient != nullptr;
  const Index N = x.rows(), d_out = prepared->spec.d_out();
  if (sdf) sdf->resize(N, 1);
  if (gradient) gradient->resize(N, 3);
  if (feature) feature->resize(N, spec_.d_out() - 1);
  constexpr Index kBlock = 1 << 16;  // a multiple of the chunk: chunk boundaries stay global
  static_assert(kBlock % kInferChunk == 0);
  Tensorf out;
  for (Index r0 = 0; r0 < N; r0 += kBlock) {
    const Index n = std::min(kBlock, N - r0);
    const Tensorf xb = x.middleRows(r0, n);
    ad::mlp_infer(*prepared, xb, with_grad, out);
    if (sdf) sdf->middleRows(r0, n) = out.leftCols(1);
    if (want_feature) feature->middleRows(r0, n) = out.middleCols(1, d_out - 1);
    if (gradient) gradient->middleRows(r0, n) = out.rightCols(3);
  }
}

}  // namespace mneu
