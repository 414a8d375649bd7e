// field/nerf_background.cpp: NeuS's background NeRF (see nerf_background.hpp).
#include <mneu/field/nerf_background.hpp>

#include <algorithm>
#include <cmath>

#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/kernel.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/networks.hpp>

namespace mneu {

using Eigen::Index;

void NerfConfig::check() const {
  auto bad = [](const std::string& what) { throw Error("model config", "nerf", what); };
  if (!enabled) return;
  if (d_in != 4) bad("d_in must be 4 ([x/r, 1/r]), got " + std::to_string(d_in));
  if (d_in_view != 3) bad("d_in_view must be 3, got " + std::to_string(d_in_view));
  if (D < 1 || W < 2) bad("D must be >= 1 and W >= 2");
  if (multires < 0 || multires > 30 || multires_view < 0 || multires_view > 30) bad("multires must be in [0, 30]");
  for (int s : skips)
    if (s < 0 || s > D - 2) bad("skip " + std::to_string(s) + " outside [0, D - 2]");
}

Tensorf nerf_contract(const Tensorf& points) {
  check_matrix(points, -1, 3, "background points");
  Tensorf out(points.rows(), 4);
  for (Index i = 0; i < points.rows(); ++i) {
    const float r = std::clamp(points.row(i).norm(), 1.f, 1e10f);  // renderer.py: .clip(1.0, 1e10)
    out.block(i, 0, 1, 3) = points.row(i) / r;
    out(i, 3) = 1.f / r;
  }
  return out;
}

bool NerfBackground::is_skip(int i) const { return std::find(cfg_.skips.begin(), cfg_.skips.end(), i) != cfg_.skips.end(); }

NerfBackground::NerfBackground(const NerfConfig& cfg, ad::ParamStore<float>& store, const std::string& prefix)
    : cfg_(cfg) {
  cfg_.check();
  auto layer = [&](const std::string& name, Index in, Index out) {
    return Layer{store.add(prefix + name + ".weight", Tensorf::Zero(out, in)),
                 store.add(prefix + name + ".bias", Tensorf::Zero(1, out))};
  };
  const Index Wd = cfg_.W, ic = cfg_.input_ch();
  for (int j = 0; j < cfg_.D; ++j) {
    const Index in = j == 0 ? ic : (is_skip(j - 1) ? Wd + ic : Wd);
    pts_.push_back(layer("pts_linears." + std::to_string(j), in, Wd));
  }
  views_ = layer("views_linears.0", Wd + cfg_.input_ch_view(), Wd / 2);
  feature_ = layer("feature_linear", Wd, Wd);
  alpha_ = layer("alpha_linear", Wd, 1);
  rgb_ = layer("rgb_linear", Wd / 2, 3);
}

void NerfBackground::init(std::uint64_t seed) {
  std::vector<Layer*> all;
  for (auto& l : pts_) all.push_back(&l);
  for (Layer* l : {&views_, &feature_, &alpha_, &rgb_}) all.push_back(l);
  for (Layer* l : all) torch_linear_init(seed, l->W.name(), l->W.mutable_value(), l->b.name(), l->b.mutable_value());
}

NerfOutput NerfBackground::forward(const Tensorf& points, const Tensorf& dirs) const {
  check_matrix(dirs, points.rows(), 3, "background view directions");
  const ad::Var<float> x = ad::constant(nerf_contract(points));
  const ad::Var<float> e = cfg_.multires > 0 ? ad::positional_encoding(x, cfg_.multires) : x;
  const ad::Var<float> d = ad::constant(Tensorf(dirs));
  const ad::Var<float> ev = cfg_.multires_view > 0 ? ad::positional_encoding(d, cfg_.multires_view) : d;
  ad::Var<float> h = e;
  for (int j = 0; j < cfg_.D; ++j) {
    h = ad::relu(ad::linear(h, pts_[j].W, pts_[j].b));
    if (is_skip(j)) h = ad::concat_cols(std::vector<ad::Var<float>>{e, h});
  }
  NerfOutput o;
  o.alpha = ad::linear(h, alpha_.W, alpha_.b);
  const ad::Var<float> f = ad::linear(h, feature_.W, feature_.b);
  h = ad::relu(ad::linear(ad::concat_cols(std::vector<ad::Var<float>>{f, ev}), views_.W, views_.b));
  o.rgb = ad::sigmoid(ad::linear(h, rgb_.W, rgb_.b));
  return o;
}

void NerfBackground::infer(const Tensorf& points, const Tensorf& dirs, Tensorf* alpha, Tensorf* rgb) const {
  check_matrix(points, -1, 3, "background points");
  check_matrix(dirs, points.rows(), 3, "background view directions");
  const Index N = points.rows(), ic = cfg_.input_ch(), icv = cfg_.input_ch_view(), Wd = cfg_.W;
  if (alpha) alpha->resize(N, 1);
  if (rgb) rgb->resize(N, 3);
  // Each layer's weights packed for the network kernel (autodiff/kernel.hpp) once per parameter state,
  // shared by all chunks: pts_ in order, then alpha, feature, views, rgb.
  std::vector<const Layer*> layers;
  for (const auto& l : pts_) layers.push_back(&l);
  for (const Layer* l : {&alpha_, &feature_, &views_, &rgb_}) layers.push_back(l);
  std::vector<const Tensorf*> weights;
  for (const Layer* l : layers) weights.push_back(&l->W.value());
  const auto packed = packed_.get(weights, [&] {
    std::vector<ad::PackedMatrix<float>> p;
    for (const Tensorf* w : weights) p.emplace_back(*w, true);
    return p;
  });
  auto dense = [&](const Tensorf& in, const Layer& l, bool relu, Tensorf& out) {
    const auto at = std::size_t(std::find(layers.begin(), layers.end(), &l) - layers.begin());
    ad::matmul_packed<float>(out, in, (*packed)[at], l.b.value().data());  // in W^T + b
    if (relu) out = out.cwiseMax(0.f);
  };
  parallel_chunks(std::size_t(N), std::size_t(kInferChunk), [&](std::size_t b0, std::size_t e0, std::size_t) {
    const Index r0 = Index(b0), n = Index(e0 - b0);
    const Tensorf x = nerf_contract(points.middleRows(r0, n));
    Tensorf e(n, ic), h, z;
    positional_encoding_into(x, cfg_.multires, e);
    h = e;
    for (int j = 0; j < cfg_.D; ++j) {
      dense(h, pts_[j], true, z);
      if (is_skip(j)) {
        h.resize(n, ic + Wd);
        h.leftCols(ic) = e;
        h.rightCols(Wd) = z;
      } else {
        h.swap(z);
      }
    }
    if (alpha) {
      dense(h, alpha_, false, z);
      alpha->middleRows(r0, n) = z;
    }
    if (!rgb) return;
    Tensorf fv(n, Wd + icv);
    dense(h, feature_, false, z);
    fv.leftCols(Wd) = z;
    positional_encoding_into(dirs.middleRows(r0, n), cfg_.multires_view, fv.rightCols(icv));
    dense(fv, views_, true, h);
    dense(h, rgb_, false, z);
    rgb->middleRows(r0, n) = (1.f / (1.f + (-z.array()).exp())).matrix();
  });
}

}  // namespace mneu
