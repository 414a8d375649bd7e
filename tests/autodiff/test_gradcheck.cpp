#include <doctest/doctest.h>

#include <cmath>
#include <cstring>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/gradcheck.hpp>
#include <mneu/autodiff/ops.hpp>

namespace test_gradcheck {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using namespace mneu::ad;

TEST_CASE("every op and network passes its finite-difference check at first and second order") {
  int n = 0;
  for (const auto& oc : op_checks()) {
    for (const auto& r : oc.run(CheckOptions{})) {
      INFO(r.name << " order " << r.order << " max_abs " << r.max_abs << " max_rel " << r.max_rel);
      CHECK(r.pass);
      CHECK(r.elements > 0);
      ++n;
    }
  }
  CHECK(n > 60);
}

TEST_CASE("gradcheck fails on an op whose backward is wrong") {
  // y = x^2 with a backward claiming 3x: the check must notice.
  TapeFn wrong = [](const std::vector<Var<double>>& v) {
    Tensor<double> y = v[0].value().array().square().matrix();
    return make_op<double>("wrong_square", std::move(y), {v[0]},
                           [](const Var<double>& g, const Var<double>&, const std::vector<Var<double>>& in) {
                             return std::vector<Var<double>>{mul(g, scale(in[0], 3.0))};
                           });
  };
  Tensor<double> x(2, 2);
  x << 0.5, -1.0, 2.0, 0.3;
  CHECK_FALSE(gradcheck("wrong", wrong, {x}).pass);
}

TEST_CASE("second derivative through create_graph equals the analytic one") {
  // f = sum(x^3): df/dx = 3x^2, d/dx sum(df/dx) = 6x.
  Tensor<double> xv(1, 3);
  xv << 0.5, -2.0, 1.5;
  auto x = param(xv);
  auto f = sum(mul(square(x), x));
  auto g = grad(std::vector<Var<double>>{f}, std::vector<Var<double>>{x}, {}, true)[0];
  for (int i = 0; i < 3; ++i) CHECK(g.value()(0, i) == doctest::Approx(3 * xv(0, i) * xv(0, i)));
  auto h = grad(std::vector<Var<double>>{sum(g)}, std::vector<Var<double>>{x})[0];
  for (int i = 0; i < 3; ++i) CHECK(h.value()(0, i) == doctest::Approx(6 * xv(0, i)));
}

TEST_CASE("softplus follows PyTorch: log1p(exp(beta x))/beta, x itself past the threshold") {
  Tensor<double> xv(1, 4);
  xv << 0.0, 0.19, 0.3, -0.5;
  auto y = softplus(constant(xv), 100.0, 20.0).value();
  CHECK(y(0, 0) == doctest::Approx(std::log(2.0) / 100).epsilon(1e-14));
  CHECK(y(0, 1) == doctest::Approx(std::log1p(std::exp(19.0)) / 100).epsilon(1e-14));
  CHECK(y(0, 2) == 0.3);  // beta x = 30 > 20: returned unchanged
  CHECK(y(0, 3) == doctest::Approx(std::log1p(std::exp(-50.0)) / 100).epsilon(1e-12));
  // Second derivative is beta s (1 - s): 25 at x = 0 for beta = 100.
  auto x = param(Tensor<double>(Tensor<double>::Zero(1, 1)));
  auto d1 = grad(std::vector<Var<double>>{sum(softplus(x, 100.0, 20.0))}, std::vector<Var<double>>{x}, {}, true)[0];
  CHECK(d1.item() == doctest::Approx(0.5));
  auto d2 = grad(std::vector<Var<double>>{sum(d1)}, std::vector<Var<double>>{x})[0];
  CHECK(d2.item() == doctest::Approx(25.0));
}

TEST_CASE("NoGrad records nothing") {
  auto a = param(Tensor<float>(Tensor<float>::Ones(2, 2)));
  NoGrad off;
  auto b = mul(a, a);
  CHECK_FALSE(b.requires_grad());
  CHECK(b.node->inputs.empty());
}

TEST_CASE("backward accumulates into leaves and a reused input gets both contributions") {
  auto a = param(Tensor<double>(Tensor<double>::Constant(1, 1, 3.0)));
  backward(mul(a, a));
  CHECK(a.grad().item() == doctest::Approx(6.0));
  backward(scale(a, 2.0));
  CHECK(a.grad().item() == doctest::Approx(8.0));
}

TEST_CASE("broadcasting rejects incompatible shapes with a message naming both") {
  auto a = constant(Tensor<float>(Tensor<float>::Ones(3, 4)));
  auto b = constant(Tensor<float>(Tensor<float>::Ones(2, 4)));
  CHECK_THROWS_WITH(add(a, b), doctest::Contains("(3 x 4) and (2 x 4)"));
}

}  // namespace test_gradcheck
