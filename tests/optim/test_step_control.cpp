#include <doctest/doctest.h>

#include <cmath>
#include <string>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/optim/adam.hpp>
#include <mneu/optim/step_control.hpp>

namespace test_step_control {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

// One parameter x (1 x 1) and Adam on it; step() sets a gradient of 1 and updates.
struct Problem {
  ad::Var<float> x = ad::param(Tensorf(Tensorf::Constant(1, 1, 2.f)), "x");
  optim::Adam adam{{x}, optim::AdamOptions{.lr = 0.1}};
  void step() {
    x.node->grad = ad::constant(Tensorf(Tensorf::Ones(1, 1)));
    adam.step();
  }
};

}  // namespace

TEST_CASE("step control: a loss that keeps rising or blows up is a divergence; a jump that comes back down is not") {
  Problem p;
  optim::StepControl sc({p.x}, p.adam, 0.1, {});
  auto feed = [&](std::initializer_list<float> losses) {
    std::string verdicts;
    long k = 0;
    for (float l : losses) {
      sc.begin(k++);
      verdicts += sc.diverging(l) ? 'D' : '.';
    }
    return verdicts;
  };
  sc.restart(0);
  CHECK(feed({1.f, 0.8f, 5.f, 2.f, 0.9f, 0.7f}) == "......");  // a jump, then back down
  sc.restart(0);
  CHECK(feed({1.f, 5.f, 6.f}) == "..D");  // above 4 x the lowest and rising twice
  sc.restart(0);
  CHECK(feed({1.f, 150.f}) == ".D");  // above 100 x the lowest at once
  sc.restart(0);
  CHECK(feed({1.f, NAN}) == ".D");
  sc.restart(0);
  CHECK(feed({1.f, 9.f, 8.f, 7.f, 6.f, 5.5f, 5.4f, 5.3f, 5.2f, 5.1f, 5.05f}) == "..........D");  // high for 10 steps
}

TEST_CASE("step control: a step back restores the last healthy state and Adam's moments, with a smaller rate") {
  Problem p;
  optim::StepControl sc({p.x}, p.adam, 0.1, {});
  sc.restart(0);
  sc.begin(0);
  CHECK(!sc.diverging(1.f));  // healthy: x = 2 at step 0 is the state to go back to
  p.step();
  const float x1 = p.x.value()(0, 0);
  sc.begin(1);
  CHECK(!sc.diverging(2.f));  // within 4 x, not within 1.5 x: not healthy
  p.step();
  sc.begin(2);
  CHECK(sc.diverging(300.f));
  CHECK(sc.step_back("test") == 0);
  CHECK(p.x.value()(0, 0) == 2.f);
  CHECK(p.adam.steps() == 0);
  CHECK(sc.lr() == doctest::Approx(0.03));
  CHECK(sc.backs() == 1);
  // The same first step again, now 0.3 x as long (Adam's first step is lr times the gradient's sign).
  p.step();
  CHECK(2.f - p.x.value()(0, 0) == doctest::Approx(0.3 * (2.f - x1)).epsilon(1e-5));
}

TEST_CASE("step control: after max_backs step backs it gives up with an Error naming why") {
  Problem p;
  optim::StepControlOptions o;
  o.max_backs = 2;
  optim::StepControl sc({p.x}, p.adam, 0.1, o);
  sc.restart(0);
  CHECK(sc.step_back("first") == 0);
  CHECK(sc.step_back("second") == 0);
  CHECK_THROWS_WITH(sc.step_back("the loss is not finite"), doctest::Contains("the loss is not finite after 2 step backs"));
}

}  // namespace test_step_control
