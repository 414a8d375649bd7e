#pragma once
// autodiff/gradcheck.hpp: finite-difference checks of the tape in double precision.
//
// For f: inputs -> output, take a fixed random projection R and L(x) = sum(R * f(x)). First order compares
// dL/dx from the tape with central differences of L; second order compares the gradient of
// h(x) = sum_i sum(R2_i * dL/dx_i(x)) (computed with create_graph) with central differences of h, where h
// itself uses the tape's first-order gradients. Tolerances as PyTorch's gradcheck: eps 1e-6, atol 1e-5,
// rtol 1e-3; an element passes when |analytic - numeric| <= atol + rtol * |numeric|.
#include <functional>
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>

namespace mneu::ad {

struct CheckResult {
  std::string name;
  int order = 1;         // 1: gradient, 2: gradient of gradient
  double max_abs = 0;    // largest |analytic - numeric|
  double max_rel = 0;    // largest |analytic - numeric| / max(|numeric|, 1e-12)
  double max_ratio = 0;  // largest |a - n| / (atol + rtol |n|): passes when <= 1
  long elements = 0;
  bool pass = false;
};

struct CheckOptions {
  double eps = 1e-6, atol = 1e-5, rtol = 1e-3;
  unsigned seed = 1;
};

using TapeFn = std::function<Var<double>(const std::vector<Var<double>>&)>;

CheckResult gradcheck(const std::string& name, const TapeFn& f, const std::vector<Tensor<double>>& inputs,
                      const CheckOptions& opt = {});
CheckResult gradgradcheck(const std::string& name, const TapeFn& f, const std::vector<Tensor<double>>& inputs,
                          const CheckOptions& opt = {});

// The registry: one entry per op (and per composite network); run() returns its first-order result
// and, where the op's backward is itself recorded, its second-order result.
struct OpCheck {
  std::string name;
  std::function<std::vector<CheckResult>(const CheckOptions&)> run;
};
const std::vector<OpCheck>& op_checks();

}  // namespace mneu::ad
