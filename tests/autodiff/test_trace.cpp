#include <doctest/doctest.h>

#include <cmath>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/autodiff/trace.hpp>

namespace test_trace {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using namespace mneu::ad;

TEST_CASE("the tape trace lists the ops of a small graph with hand-computed adjoint norms") {
  // L = 0.5 * sum(x^2), x = [[1, 2], [3, 4]]:
  //   scale: value 15, adjoint 1;  sum (op sum_to): value 30, adjoint 0.5;
  //   square: value [[1,4],[9,16]] (norm sqrt 354), adjoint 0.5 * ones (norm 1);
  //   leaf x: value norm sqrt 30, adjoint x (norm sqrt 30).
  Tensord xv(2, 2);
  xv << 1, 2, 3, 4;
  Var<double> x = param(xv, "x");
  Var<double> L = scale(sum(square(x)), 0.5);
  Trace t;
  {
    TraceScope on(t);
    backward(L);
  }
  REQUIRE(t.entries.size() == 4);
  CHECK(t.passes == 1);
  const char* ops[] = {"scale", "sum_to", "square", "leaf"};  // sum(a) is sum_to(a, 1, 1) (ops.cpp)
  const double vals[] = {15, 30, std::sqrt(354.0), std::sqrt(30.0)};
  const double adjs[] = {1, 0.5, 1, std::sqrt(30.0)};
  for (int i = 0; i < 4; ++i) {
    CAPTURE(i);
    CHECK(t.entries[i].op == ops[i]);
    CHECK(t.entries[i].step == std::size_t(i));
    CHECK(t.entries[i].value_norm == doctest::Approx(vals[i]).epsilon(1e-12));
    CHECK(t.entries[i].adjoint_norm == doctest::Approx(adjs[i]).epsilon(1e-12));
  }
  CHECK(t.entries[3].name == "x");
  CHECK(t.entries[2].rows == 2);
  CHECK(t.entries[2].cols == 2);
  CHECK(t.entries[0].rows == 1);
  CHECK(t.first_nonfinite_adjoint() == -1);
  const std::string text = t.to_text();
  CHECK(text.find("square 2x2") != std::string::npos);
  // Without a scope nothing is recorded.
  x.zero_grad();
  backward(L);
  CHECK(t.entries.size() == 4);
}

TEST_CASE("the tape trace points at the op where a non-finite adjoint starts") {
  // L = sum(sqrt(x)) at x = [0, 4]: d sqrt / dx = 1 / (2 sqrt x) is Inf at 0; sum and sqrt get finite
  // adjoints (ones), the leaf gets [Inf, 0.25].
  Tensord xv(1, 2);
  xv << 0, 4;
  Var<double> x = param(xv, "x");
  Var<double> L = sum(sqrt(x));
  Trace t;
  {
    TraceScope on(t);
    grad(std::vector<Var<double>>{L}, std::vector<Var<double>>{x});
  }
  REQUIRE(t.entries.size() == 3);
  CHECK(t.entries[1].op == "sqrt");
  CHECK(t.entries[1].adjoint_norm == doctest::Approx(std::sqrt(2.0)));
  CHECK(t.first_nonfinite_adjoint() == 2);
  CHECK(t.entries[2].op == "leaf");
  CHECK(std::isinf(t.entries[2].adjoint_norm));
  CHECK(t.to_text().find("<-- first non-finite adjoint") != std::string::npos);
}

TEST_CASE("each backward call in a trace scope is its own pass") {
  Var<double> x = param(Tensord(Tensord::Ones(3, 1)), "x");
  Trace t;
  TraceScope on(t);
  backward(sum(x));
  backward(sum(scale(x, 2.0)));
  CHECK(t.passes == 2);
  REQUIRE(t.entries.size() == 5);
  CHECK(t.entries[2].pass == 1);
  CHECK(t.entries[2].step == 0);
  CHECK(t.entries[4].adjoint_norm == doctest::Approx(2 * std::sqrt(3.0)));
}

}  // namespace test_trace
