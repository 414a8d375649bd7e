// field/color_network.cpp: NeuS's colour network, mode idr (see color_network.hpp).
#include <mneu/field/color_network.hpp>

#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/kernel.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/networks.hpp>

namespace mneu {

using Eigen::Index;

void ColorConfig::check() const {
  auto bad = [](const std::string& what) { throw Error("model config", "color", what); };
  if (mode != "idr") bad("mode '" + mode + "' is not supported (only idr)");
  if (d_in != 9) bad("mode idr needs d_in = 9 (point, view direction, normal), got " + std::to_string(d_in));
  if (d_feature < 0) bad("d_feature must be >= 0");
  if (d_out < 1 || d_hidden < 1 || n_layers < 0) bad("d_out, d_hidden must be >= 1 and n_layers >= 0");
  if (multires_view < 0 || multires_view > 30) bad("multires_view must be in [0, 30]");
}

ColorNetwork::ColorNetwork(const ColorConfig& cfg, ad::ParamStore<float>& store, const std::string& prefix)
    : cfg_(cfg) {
  cfg_.check();
  for (int l = 0; l <= cfg_.n_layers; ++l) {
    const std::string p = prefix + "lin" + std::to_string(l) + ".";
    const Index in = l == 0 ? cfg_.in_dim() : cfg_.d_hidden;
    const Index out = l == cfg_.n_layers ? cfg_.d_out : cfg_.d_hidden;
    b_.push_back(store.add(p + "bias", Tensorf::Zero(1, out)));
    g_.push_back(store.add(p + "weight_g", Tensorf::Zero(out, 1)));
    v_.push_back(store.add(p + "weight_v", Tensorf::Zero(out, in)));
  }
}

void ColorNetwork::init(std::uint64_t seed) {
  for (std::size_t l = 0; l < v_.size(); ++l) {
    torch_linear_init(seed, v_[l].name(), v_[l].mutable_value(), b_[l].name(), b_[l].mutable_value());
    g_[l].mutable_value() = row_norms(v_[l].value());
  }
}

ad::Var<float> ColorNetwork::forward(const ad::Var<float>& points, const ad::Var<float>& normals,
                                     const ad::Var<float>& view_dirs, const ad::Var<float>& features) const {
  const Index N = points.rows();
  check_matrix(points.value(), -1, 3, "colour network points");
  check_matrix(normals.value(), N, 3, "colour network normals");
  check_matrix(view_dirs.value(), N, 3, "colour network view directions");
  if (cfg_.d_feature > 0) check_matrix(features.value(), N, cfg_.d_feature, "colour network features");
  const ad::Var<float> ev =
      cfg_.multires_view > 0 ? ad::positional_encoding(view_dirs, cfg_.multires_view) : view_dirs;
  std::vector<ad::Var<float>> parts{points, ev, normals};
  if (cfg_.d_feature > 0) parts.push_back(features);
  ad::Var<float> h = ad::concat_cols(parts);
  const int L = int(v_.size());
  for (int l = 0; l < L; ++l) {
    h = ad::linear(h, ad::weight_norm(g_[l], v_[l]), b_[l]);
    if (l < L - 1) h = ad::relu(h);
  }
  return cfg_.squeeze_out ? ad::sigmoid(h) : h;
}

Tensorf ColorNetwork::infer(const Tensorf& points, const Tensorf& normals, const Tensorf& view_dirs,
                            const Tensorf& features) const {
  const Index N = points.rows();
  check_matrix(points, -1, 3, "colour network points");
  check_matrix(normals, N, 3, "colour network normals");
  check_matrix(view_dirs, N, 3, "colour network view directions");
  if (cfg_.d_feature > 0) check_matrix(features, N, cfg_.d_feature, "colour network features");
  // W normalised and packed for the network kernel (autodiff/kernel.hpp) once per parameter state.
  const auto packed = packed_.get(values_of({&g_, &v_}), [&] {
    std::vector<ad::PackedMatrix<float>> Wp;
    for (const auto& w : weight_norm_values(g_, v_)) Wp.emplace_back(w, true);
    return Wp;
  });
  const std::vector<ad::PackedMatrix<float>>& Wp = *packed;
  const int L = int(Wp.size());
  const Index ev = encoded_dim(3, cfg_.multires_view);
  Tensorf out(N, cfg_.d_out);
  parallel_chunks(std::size_t(N), std::size_t(kInferChunk), [&](std::size_t b0, std::size_t e0, std::size_t) {
    const Index r0 = Index(b0), n = Index(e0 - b0);
    Tensorf h(n, cfg_.in_dim());
    h.leftCols(3) = points.middleRows(r0, n);
    positional_encoding_into(view_dirs.middleRows(r0, n), cfg_.multires_view, h.middleCols(3, ev));
    h.middleCols(3 + ev, 3) = normals.middleRows(r0, n);
    if (cfg_.d_feature > 0) h.rightCols(cfg_.d_feature) = features.middleRows(r0, n);
    Tensorf z;
    for (int l = 0; l < L; ++l) {
      ad::matmul_packed<float>(z, h, Wp[l], b_[l].value().data());  // h W^T + b
      if (l < L - 1) z = z.cwiseMax(0.f);
      h.swap(z);
    }
    if (cfg_.squeeze_out) h = (1.f / (1.f + (-h.array()).exp())).matrix();
    out.middleRows(r0, n) = h;
  });
  return out;
}

}  // namespace mneu
