// Checked numerics (autodiff/numerics.hpp): the first op producing NaN/Inf is named with its inputs.
#include <doctest/doctest.h>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/numerics.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/autodiff/params.hpp>
#include <mneu/core/parallel.hpp>

#include <atomic>
#include <thread>

namespace test_numerics {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using namespace mneu::ad;

namespace {
Tensorf filled(int r, int c, float v) { return Tensorf::Constant(r, c, v); }
}  // namespace

TEST_CASE("check-numerics: log(-1) names the op, the input range and the parameter") {
  ParamStore<float> ps;
  Var<float> p = ps.add("net.bias", filled(2, 3, 1.f));
  CheckNumerics on;
  const Var<float> shifted = add_scalar(p, -2.f);  // all -1: finite, no report
  try {
    (void)log(shifted);
    FAIL("log(-1) did not throw");
  } catch (const NumericsError& e) {
    const std::string m = e.what();
    CHECK(e.op == "log");
    CHECK(e.backward_of.empty());
    CHECK(m.find("op 'log'") != std::string::npos);
    CHECK(m.find("output (2 x 3)") != std::string::npos);
    CHECK(m.find("6 NaN") != std::string::npos);
    CHECK(m.find("input 0 [add_scalar] (2 x 3) min -1 max -1, 0 NaN, 0 Inf") != std::string::npos);
    REQUIRE(e.parameters.size() == 1);
    CHECK(e.parameters[0] == "net.bias");
    CHECK(m.find("parameters involved: net.bias") != std::string::npos);
  }
}

TEST_CASE("check-numerics off: the same tape runs and yields NaN silently") {
  CheckNumerics off(false);
  Var<float> p = param(filled(1, 1, -1.f), "p");
  const Var<float> y = log(p);
  CHECK(std::isnan(y.item()));
}

TEST_CASE("check-numerics: a NaN in a backward rule names the rule's op") {
  // sqrt(0) is finite (0) but its adjoint g / (2 sqrt(0)) is Inf.
  Var<float> p = param(filled(1, 2, 0.f), "w");
  CheckNumerics on;
  const Var<float> y = sum(sqrt(p));
  try {
    backward(y);
    FAIL("the backward of sqrt(0) did not throw");
  } catch (const NumericsError& e) {
    CHECK(e.op == "div");
    CHECK(e.backward_of == "sqrt");
    CHECK(std::string(e.what()).find("in the backward of 'sqrt'") != std::string::npos);
    REQUIRE(e.parameters.size() == 1);
    CHECK(e.parameters[0] == "w");
  }
}

TEST_CASE("check-numerics: the fused MLP's output is checked and names its weights") {
  MlpSpec sp;
  sp.d_in = 3;
  sp.multires = 0;
  sp.dims = {4, 1};
  ParamStore<float> ps;
  Tensorf w0 = filled(4, 3, 0.1f);
  w0(1, 2) = std::numeric_limits<float>::quiet_NaN();  // a poisoned weight
  std::vector<Var<float>> W{ps.add("sdf.lin0.weight", w0), ps.add("sdf.lin1.weight", filled(1, 4, 0.1f))};
  std::vector<Var<float>> b{ps.add("sdf.lin0.bias", filled(1, 4, 0.f)), ps.add("sdf.lin1.bias", filled(1, 1, 0.f))};
  const Var<float> x = constant(filled(5, 3, 0.5f));
  CheckNumerics on;
  try {
    (void)fused_mlp(sp, x, W, b, true);
    FAIL("a NaN weight did not throw");
  } catch (const NumericsError& e) {
    CHECK(e.op == "fused_mlp");
    const std::string m = e.what();
    CHECK(m.find("input 1 'sdf.lin0.weight' (4 x 3) min 0.1 max 0.1, 1 NaN, 0 Inf") != std::string::npos);
    CHECK(e.parameters.size() == 4);
  }
}

TEST_CASE("check-numerics: finite graphs pass, forward and backward, and the switch is restored") {
  CHECK_FALSE(numerics_checked());
  {
    CheckNumerics on;
    CHECK(numerics_checked());
    Var<float> p = param(filled(3, 2, 2.f), "p");
    const Var<float> y = sum(mul(log(p), sqrt(p)));
    backward(y);
    CHECK(std::isfinite(p.grad().value()(0, 0)));
  }
  CHECK_FALSE(numerics_checked());
}

TEST_CASE("check-numerics is scoped to its owner: another thread's computation is not checked") {
  // Thread A holds a check and thread B none, at the same time: A's NaN throws, B's passes silently,
  // and neither switches the other.
  std::atomic<int> stage{0};
  std::atomic<bool> b_checked{true}, b_nan{false};
  std::thread b([&] {
    while (stage.load() < 1) std::this_thread::yield();  // A's check is installed
    b_checked = numerics_checked();
    b_nan = std::isnan(log(param(filled(1, 1, -1.f), "b")).item());
    stage = 2;
  });
  NumericsCheck check;
  {
    NumericsScope scope(&check);
    stage = 1;
    while (stage.load() < 2) std::this_thread::yield();
    CHECK_THROWS_AS((void)log(param(filled(1, 1, -1.f), "a")), NumericsError);
  }
  b.join();
  CHECK_FALSE(b_checked.load());
  CHECK(b_nan.load());
  CHECK_FALSE(numerics_checked());
}

TEST_CASE("check-numerics reaches the tasks its thread starts, counts what it checked, and stays there") {
  ThreadScope threads(2);
  NumericsCheck check;
  std::atomic<int> thrown{0};
  {
    NumericsScope scope(&check);
    parallel_chunks(16, 1, [&](std::size_t, std::size_t, std::size_t) {
      try {
        (void)log(param(filled(1, 1, -1.f), "p"));
      } catch (const NumericsError&) {
        ++thrown;
      }
    });
  }
  CHECK(thrown == 16);
  CHECK(check.tensors_checked() == 16);
  // After the scope, neither this thread nor the workers check.
  std::atomic<int> checked{0};
  parallel_chunks(16, 1, [&](std::size_t, std::size_t, std::size_t) {
    if (numerics_checked()) ++checked;
    (void)log(param(filled(1, 1, -1.f), "p"));
  });
  CHECK(checked == 0);
  CHECK(check.tensors_checked() == 16);
}

}  // namespace test_numerics
