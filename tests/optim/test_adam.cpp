#include <doctest/doctest.h>

#include <cmath>
#include <random>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/optim/adam.hpp>

namespace test_adam {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using namespace mneu::ad;
using mneu::optim::Adam;

namespace {
void set_grad(Var<float>& p, float g) { p.node->grad = constant(Tensor<float>(Tensor<float>::Constant(1, 1, g))); }
}

TEST_CASE("one Adam step and the next equal hand-computed PyTorch values") {
  // Values from the update rule evaluated by hand in double precision (see the header's equations).
  auto p = param(Tensor<float>(Tensor<float>::Constant(1, 1, 1.0f)), "p");
  Adam adam({p}, {.lr = 0.1});
  set_grad(p, 0.5f);
  adam.step();
  CHECK(p.item() == doctest::Approx(0.900000002).epsilon(2e-6));
  set_grad(p, -0.25f);
  adam.step();
  CHECK(p.item() == doctest::Approx(0.8733662987078463).epsilon(1e-6));
}

TEST_CASE("Adam weight decay adds the L2 term to the gradient as PyTorch does") {
  auto p = param(Tensor<float>(Tensor<float>::Constant(1, 1, -2.0f)), "p");
  Adam adam({p}, {.lr = 0.01, .weight_decay = 0.1});
  const float gs[] = {0.3f, 0.3f, -1.0f};
  const double expect[] = {-2.009999999, -2.0199972520996248, -2.0145502705740546};
  for (int i = 0; i < 3; ++i) {
    set_grad(p, gs[i]);
    adam.step();
    CHECK(p.item() == doctest::Approx(expect[i]).epsilon(1e-6));
  }
}

TEST_CASE("parameter groups: own learning rate by prefix, frozen groups never move") {
  auto a = param(Tensor<float>(Tensor<float>::Constant(1, 1, 1.f)), "sdf.lin0.bias");
  auto b = param(Tensor<float>(Tensor<float>::Constant(1, 1, 1.f)), "color.lin0.bias");
  auto c = param(Tensor<float>(Tensor<float>::Constant(1, 1, 1.f)), "variance");
  Adam adam({a, b, c}, {.lr = 0.1}, {{"sdf.", 0.01, false}, {"color.", 0.0, true}});
  CHECK_FALSE(b.requires_grad());
  set_grad(a, 1.f);
  set_grad(b, 1.f);
  set_grad(c, 1.f);
  adam.step();
  CHECK(a.item() == doctest::Approx(0.99).epsilon(1e-6));
  CHECK(b.item() == 1.f);
  CHECK(c.item() == doctest::Approx(0.9).epsilon(1e-6));
}

TEST_CASE("NeuS schedule: linear warm-up then cosine down to alpha") {
  auto f = optim::neus_schedule(100, 1100, 0.05);
  CHECK(f(50) == doctest::Approx(0.5));
  CHECK(f(100) == doctest::Approx(1.0));
  CHECK(f(600) == doctest::Approx(0.525));
  CHECK(f(1100) == doctest::Approx(0.05));
}

TEST_CASE("saved and restored Adam state continues exactly as the uninterrupted run") {
  auto run = [](bool restart) {
    auto p = param(Tensor<float>(Tensor<float>::Constant(2, 2, 0.5f)), "w");
    auto opt = std::make_unique<Adam>(std::vector<Var<float>>{p}, optim::AdamOptions{.lr = 0.05});
    for (int i = 0; i < 6; ++i) {
      if (restart && i == 3) {
        auto st = opt->state();
        opt = std::make_unique<Adam>(std::vector<Var<float>>{p}, optim::AdamOptions{.lr = 0.05});
        opt->load_state(st, "mem");
      }
      p.zero_grad();
      backward(sum(square(add_scalar(p, -0.1f * float(i)))));
      opt->step();
    }
    return p.value();
  };
  const Tensor<float> a = run(false), b = run(true);
  CHECK((a.array() == b.array()).all());
}

TEST_CASE("Adam trains a small MLP to fit sin(3x) to mean squared error below 2e-3") {
  // Seed 2: from seed 1 the run can end on a plateau near the bound, and whether it does turns on rounding
  // (final loss 1.7e-5 to 5e-3 under 1e-6 relative changes of lr or a different product kernel); from seed 2
  // it ends at 2e-6 to 5e-6 under the same changes.
  std::mt19937_64 rng(2);
  std::normal_distribution<float> n(0, 1);
  auto init = [&](int r, int c, float s) {
    Tensor<float> t(r, c);
    for (Eigen::Index i = 0; i < t.size(); ++i) t.data()[i] = n(rng) * s;
    return t;
  };
  auto W0 = param(init(32, 1, 1.0f), "l0.w"), b0 = param(init(1, 32, 0.5f), "l0.b");
  auto W1 = param(init(32, 32, 0.18f), "l1.w"), b1 = param(init(1, 32, 0.1f), "l1.b");
  auto W2 = param(init(1, 32, 0.18f), "l2.w"), b2 = param(init(1, 1, 0.0f), "l2.b");
  Tensor<float> x(128, 1), y(128, 1);
  for (int i = 0; i < 128; ++i) {
    x(i, 0) = -1.f + 2.f * float(i) / 127.f;
    y(i, 0) = std::sin(3.f * x(i, 0));
  }
  Adam adam({W0, b0, W1, b1, W2, b2}, {.lr = 1e-2});
  float loss = 0;
  for (int it = 0; it < 1500; ++it) {
    adam.zero_grad();
    auto h = softplus(linear(constant(x), W0, b0), 2.f, 20.f);
    h = softplus(linear(h, W1, b1), 2.f, 20.f);
    auto l = mean(square(sub(linear(h, W2, b2), constant(y))));
    backward(l);
    adam.step();
    loss = l.item();
  }
  CHECK(loss < 2e-3f);
}

}  // namespace test_adam
