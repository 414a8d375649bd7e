#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <random>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/parallel.hpp>

namespace test_fused_mlp {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using namespace mneu::ad;

namespace {

template <class S>
struct Net {
  MlpSpec spec;
  std::vector<Var<S>> W, b;
  Net(const MlpSpec& s, unsigned seed, double wscale) : spec(s) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> n(0, 1);
    for (int l = 0; l < s.layers(); ++l) {
      Tensor<S> w(s.dims[l], s.in_dim(l));
      for (Eigen::Index i = 0; i < w.size(); ++i) w.data()[i] = S(n(rng) * wscale / std::sqrt(double(s.in_dim(l))));
      Tensor<S> bb(1, s.dims[l]);
      for (Eigen::Index i = 0; i < bb.size(); ++i) bb.data()[i] = S(0.05 * n(rng));
      W.push_back(param(std::move(w), "lin" + std::to_string(l) + ".weight"));
      b.push_back(param(std::move(bb), "lin" + std::to_string(l) + ".bias"));
    }
  }
};

template <class S>
Tensor<S> points(int n, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  Tensor<S> x(n, 3);
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = S(u(rng));
  return x;
}

}  // namespace

TEST_CASE("fused MLP equals the composite network: output, input gradient and all parameter gradients") {
  // NeuS layout at reduced width, 600 rows so that several chunks and groups are exercised.
  const MlpSpec s = MlpSpec::neus_sdf(48, 8, 6, 1.3f, {4}, 9);
  Net<double> net(s, 3, 1.0);
  const auto xv = points<double>(600, 4);
  auto x1 = param(Tensor<double>(xv)), x2 = param(Tensor<double>(xv));
  auto yf = fused_mlp(s, x1, net.W, net.b, true);
  auto yc = composite_mlp(s, x2, net.W, net.b, true);
  CHECK((yf.value() - yc.value()).cwiseAbs().maxCoeff() < 1e-12);
  // A loss on both y and grad_x y (Eikonal-like plus a linear term) so that both adjoint paths run.
  auto loss = [&](const Var<double>& y) {
    auto g = slice_cols(y, s.d_out(), 3);
    return add(mean(square(add_scalar(rownorm(g), -1.0))), mean(mul(slice_cols(y, 0, s.d_out()), slice_cols(y, 0, s.d_out()))));
  };
  std::vector<Var<double>> wrt{x1};
  wrt.insert(wrt.end(), net.W.begin(), net.W.end());
  wrt.insert(wrt.end(), net.b.begin(), net.b.end());
  auto gf = grad(std::vector<Var<double>>{loss(yf)}, wrt);
  wrt[0] = x2;
  auto gc = grad(std::vector<Var<double>>{loss(yc)}, wrt);
  for (std::size_t k = 0; k < gf.size(); ++k) {
    const double scale = std::max(1e-8, gc[k].value().cwiseAbs().maxCoeff());
    INFO("input " << k);
    CHECK((gf[k].value() - gc[k].value()).cwiseAbs().maxCoeff() / scale < 1e-9);
  }
}

TEST_CASE("inference path equals the fused op's forward bit for bit") {
  const MlpSpec s = MlpSpec::neus_sdf(64, 4, 6, 1.f, {2}, 17);
  Net<float> net(s, 5, 1.0);
  const auto xv = points<float>(1000, 6);
  auto y = fused_mlp(s, constant(xv), net.W, net.b, true).value();
  std::vector<Tensor<float>> W, b;
  for (auto& w : net.W) W.push_back(w.value());
  for (auto& v : net.b) b.push_back(v.value());
  Tensor<float> out;
  mlp_infer(s, W, b, xv, true, out);
  REQUIRE(out.rows() == y.rows());
  CHECK(std::memcmp(out.data(), y.data(), sizeof(float) * y.size()) == 0);
}

TEST_CASE("fused MLP forward and backward are bit-identical with 1 and 2 threads") {
  const MlpSpec s = MlpSpec::neus_sdf(64, 8, 6, 1.f, {4}, 65);
  auto run = [&](int threads) {
    ThreadScope scope(threads);
    Net<float> net(s, 7, 1.0);
    auto y = fused_mlp(s, constant(points<float>(5000, 8)), net.W, net.b, true);
    auto g = slice_cols(y, s.d_out(), 3);
    backward(mean(square(add_scalar(rownorm(g), -1.f))));
    std::vector<float> bytes(y.value().data(), y.value().data() + y.value().size());
    for (auto& w : net.W) bytes.insert(bytes.end(), w.grad().value().data(), w.grad().value().data() + w.grad().value().size());
    return bytes;
  };
  const auto a = run(1), b = run(2);
  REQUIRE(a.size() == b.size());
  CHECK(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

TEST_CASE("the fused softplus and its derivative match log1p(exp(beta z)) / beta and sigmoid(beta z) in float") {
  // A one-unit network whose output is softplus(x) and whose input gradient is sigmoid(beta x), over beta x
  // in [-30, 30] (the threshold at 20 included), against long double from the same float beta z.
  MlpSpec s;
  s.d_in = 1;
  s.multires = 0;
  s.dims = {1, 1};
  const int n = 6001;
  Tensor<float> x(n, 1);
  for (int i = 0; i < n; ++i) x(i, 0) = -0.3f + 0.6f * float(i) / float(n - 1);
  const std::vector<Tensor<float>> W{Tensor<float>::Ones(1, 1), Tensor<float>::Ones(1, 1)};
  const std::vector<Tensor<float>> b{Tensor<float>::Zero(1, 1), Tensor<float>::Zero(1, 1)};
  Tensor<float> out;
  mlp_infer(s, W, b, x, true, out);
  double worst_f = 0, worst_g = 0;
  for (int i = 0; i < n; ++i) {
    const long double z = x(i, 0), bz = x(i, 0) * 100.f;  // beta z rounded to float, as both sides compute it
    const long double f = bz > 20 ? z : std::log1p(std::exp(bz)) / 100, g = bz > 20 ? 1 : 1 / (1 + std::exp(-bz));
    worst_f = std::max(worst_f, double(std::abs(out(i, 0) - f) / f));
    worst_g = std::max(worst_g, double(std::abs(out(i, 1) - g) / g));
  }
  CHECK(worst_f < 6e-7);  // a few float roundings (2^-24 = 6e-8)
  CHECK(worst_g < 6e-7);
}

TEST_CASE("NeuS spec has the reference layer sizes") {
  const MlpSpec s = MlpSpec::neus_sdf();
  CHECK(s.enc_dim() == 39);
  REQUIRE(s.layers() == 9);
  CHECK(s.dims[3] == 217);
  CHECK(s.in_dim(4) == 256);
  CHECK(s.dims[8] == 257);
  CHECK(s.in_dim(0) == 39);
}

}  // namespace test_fused_mlp
