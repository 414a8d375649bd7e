#include <mneu/autodiff/gradcheck.hpp>

#include <cmath>
#include <random>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/ops.hpp>

namespace mneu::ad {

namespace {

Tensor<double> randn(Eigen::Index r, Eigen::Index c, std::mt19937_64& rng, double lo = -1, double hi = 1) {
  std::uniform_real_distribution<double> u(lo, hi);
  Tensor<double> t(r, c);
  for (Eigen::Index i = 0; i < t.size(); ++i) t.data()[i] = u(rng);
  return t;
}

std::vector<Var<double>> as_params(const std::vector<Tensor<double>>& xs) {
  std::vector<Var<double>> v;
  for (const auto& x : xs) v.push_back(param(Tensor<double>(x)));
  return v;
}

void compare(CheckResult& r, const Tensor<double>& analytic, const Tensor<double>& numeric, const CheckOptions& o) {
  for (Eigen::Index i = 0; i < analytic.size(); ++i) {
    const double a = analytic.data()[i], n = numeric.data()[i], d = std::abs(a - n);
    r.max_abs = std::max(r.max_abs, d);
    r.max_rel = std::max(r.max_rel, d / std::max(std::abs(n), 1e-12));
    r.max_ratio = std::max(r.max_ratio, std::isfinite(d) ? d / (o.atol + o.rtol * std::abs(n)) : INFINITY);
    ++r.elements;
  }
}

// Central differences of a scalar function of the inputs, one element at a time.
std::vector<Tensor<double>> numeric_grad(const std::function<double(const std::vector<Tensor<double>>&)>& L,
                                         std::vector<Tensor<double>> xs, double eps) {
  std::vector<Tensor<double>> g;
  for (std::size_t k = 0; k < xs.size(); ++k) {
    Tensor<double> gk(xs[k].rows(), xs[k].cols());
    for (Eigen::Index i = 0; i < xs[k].size(); ++i) {
      const double x0 = xs[k].data()[i];
      xs[k].data()[i] = x0 + eps;
      const double lp = L(xs);
      xs[k].data()[i] = x0 - eps;
      const double lm = L(xs);
      xs[k].data()[i] = x0;
      gk.data()[i] = (lp - lm) / (2 * eps);
    }
    g.push_back(std::move(gk));
  }
  return g;
}

Var<double> project(const Var<double>& y, const Tensor<double>& R) { return sum(mul(y, constant(Tensor<double>(R)))); }

}  // namespace

CheckResult gradcheck(const std::string& name, const TapeFn& f, const std::vector<Tensor<double>>& inputs,
                      const CheckOptions& opt) {
  std::mt19937_64 rng(opt.seed);
  CheckResult r{name, 1};
  auto xs = as_params(inputs);
  const Var<double> y = f(xs);
  const Tensor<double> R = randn(y.rows(), y.cols(), rng);
  const auto ga = grad(std::vector<Var<double>>{project(y, R)}, xs);
  auto L = [&](const std::vector<Tensor<double>>& v) {
    NoGrad off;
    std::vector<Var<double>> c;
    for (const auto& t : v) c.push_back(constant(Tensor<double>(t)));
    return project(f(c), R).item();
  };
  const auto gn = numeric_grad(L, inputs, opt.eps);
  for (std::size_t k = 0; k < xs.size(); ++k) compare(r, ga[k].value(), gn[k], opt);
  r.pass = r.max_ratio <= 1.0;
  return r;
}

CheckResult gradgradcheck(const std::string& name, const TapeFn& f, const std::vector<Tensor<double>>& inputs,
                          const CheckOptions& opt) {
  std::mt19937_64 rng(opt.seed + 7);
  CheckResult r{name, 2};
  Tensor<double> R;
  std::vector<Tensor<double>> R2;
  {
    auto xs = as_params(inputs);
    const Var<double> y = f(xs);
    R = randn(y.rows(), y.cols(), rng);
    for (const auto& x : inputs) R2.push_back(randn(x.rows(), x.cols(), rng));
  }
  // h(x) = sum_k <R2_k, dL/dx_k>, built with create_graph so that it is differentiable.
  auto h = [&](const std::vector<Var<double>>& xs) {
    const auto g = grad(std::vector<Var<double>>{project(f(xs), R)}, xs, {}, /*create_graph=*/true);
    Var<double> acc = scalar(0.0);
    for (std::size_t k = 0; k < xs.size(); ++k) acc = add(acc, project(g[k], R2[k]));
    return acc;
  };
  auto xs = as_params(inputs);
  const auto ga = grad(std::vector<Var<double>>{h(xs)}, xs);
  auto H = [&](const std::vector<Tensor<double>>& v) { return h(as_params(v)).item(); };
  const auto gn = numeric_grad(H, inputs, opt.eps);
  for (std::size_t k = 0; k < xs.size(); ++k) compare(r, ga[k].value(), gn[k], opt);
  r.pass = r.max_ratio <= 1.0;
  return r;
}

// ---- the registry ----------------------------------------------------------------------------------

namespace {

using V = Var<double>;
using Vs = std::vector<V>;
using T = Tensor<double>;

OpCheck both(std::string name, TapeFn f, std::function<std::vector<T>(std::mt19937_64&)> make) {
  return {name, [name, f, make](const CheckOptions& o) {
            std::mt19937_64 rng(o.seed * 7919 + std::hash<std::string>{}(name));
            const auto in = make(rng);
            return std::vector<CheckResult>{gradcheck(name, f, in, o), gradgradcheck(name, f, in, o)};
          }};
}

OpCheck first_only(std::string name, TapeFn f, std::function<std::vector<T>(std::mt19937_64&)> make) {
  return {name, [name, f, make](const CheckOptions& o) {
            std::mt19937_64 rng(o.seed * 7919 + std::hash<std::string>{}(name));
            return std::vector<CheckResult>{gradcheck(name, f, make(rng), o)};
          }};
}

// Values bounded away from a kink at k (relu, abs, clamp bounds): |x - k| >= 0.1.
T away_from(T t, double k) {
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    double& x = t.data()[i];
    if (std::abs(x - k) < 0.1) x = k + (x >= k ? 0.1 : -0.1) + (x - k);
  }
  return t;
}

MlpSpec small_spec(float beta, float scale) {
  MlpSpec s = MlpSpec::neus_sdf(/*hidden=*/20, /*n_layers=*/3, /*multires=*/2, scale, /*skip=*/{2}, /*d_out=*/4);
  s.beta = beta;
  return s;
}

std::vector<T> mlp_inputs(const MlpSpec& s, std::mt19937_64& rng, double wscale, int n = 5) {
  std::vector<T> in{randn(n, s.d_in, rng, -0.8, 0.8)};
  for (int l = 0; l < s.layers(); ++l) in.push_back(randn(s.dims[l], s.in_dim(l), rng, -wscale, wscale));
  for (int l = 0; l < s.layers(); ++l) in.push_back(randn(1, s.dims[l], rng, -0.05, 0.05));
  return in;
}

TapeFn mlp_fn(const MlpSpec& s, bool fused, bool with_grad) {
  return [s, fused, with_grad](const Vs& v) {
    const int L = s.layers();
    Vs W(v.begin() + 1, v.begin() + 1 + L), b(v.begin() + 1 + L, v.end());
    return fused ? fused_mlp(s, v[0], W, b, with_grad) : composite_mlp(s, v[0], W, b, with_grad);
  };
}

// Inputs: one r x k matrix in [lo, hi); two matrices, the second in [lo2, hi2).
auto un(int r, int k, double lo = -1, double hi = 1) {
  return [=](std::mt19937_64& g) { return std::vector<T>{randn(r, k, g, lo, hi)}; };
}
auto bin(int r1, int c1, int r2, int c2, double lo2 = -1, double hi2 = 1) {
  return [=](std::mt19937_64& g) { return std::vector<T>{randn(r1, c1, g), randn(r2, c2, g, lo2, hi2)}; };
}

// Arithmetic with every broadcast form, and the elementwise functions.
void add_elementwise_checks(std::vector<OpCheck>& c) {
  const std::vector<std::tuple<std::string, int, int>> shapes{{"same", 3, 4}, {"row", 1, 4}, {"col", 3, 1}, {"scalar", 1, 1}};
  for (auto& [tag, r, k] : shapes) {
    c.push_back(both("add/" + tag, [](const Vs& v) { return add(v[0], v[1]); }, bin(3, 4, r, k)));
    c.push_back(both("sub/" + tag, [](const Vs& v) { return sub(v[0], v[1]); }, bin(3, 4, r, k)));
    c.push_back(both("mul/" + tag, [](const Vs& v) { return mul(v[0], v[1]); }, bin(3, 4, r, k)));
    c.push_back(both("div/" + tag, [](const Vs& v) { return div(v[0], v[1]); }, bin(3, 4, r, k, 0.5, 2.0)));
  }
  c.push_back(both("mul/broadcast-left", [](const Vs& v) { return mul(v[0], v[1]); }, bin(1, 4, 3, 4)));
  c.push_back(both("scale", [](const Vs& v) { return scale(v[0], 2.5); }, un(3, 4)));
  c.push_back(both("add_scalar", [](const Vs& v) { return add_scalar(v[0], 0.7); }, un(3, 4)));
  c.push_back(both("neg", [](const Vs& v) { return neg(v[0]); }, un(3, 4)));
  c.push_back(both("exp", [](const Vs& v) { return exp(v[0]); }, un(3, 4)));
  c.push_back(both("log", [](const Vs& v) { return log(v[0]); }, un(3, 4, 0.3, 2.0)));
  c.push_back(both("sqrt", [](const Vs& v) { return sqrt(v[0]); }, un(3, 4, 0.3, 2.0)));
  c.push_back(both("square", [](const Vs& v) { return square(v[0]); }, un(3, 4)));
  c.push_back(both("sigmoid", [](const Vs& v) { return sigmoid(v[0]); }, un(3, 4, -3, 3)));
  c.push_back(both("relu", [](const Vs& v) { return relu(mul(v[0], v[0])); },  // composite keeps 2nd order non-trivial
                   [](std::mt19937_64& g) { return std::vector<T>{away_from(randn(3, 4, g), 0)}; }));
  c.push_back(both("sin", [](const Vs& v) { return sin(v[0]); }, un(3, 4, -3, 3)));
  c.push_back(both("cos", [](const Vs& v) { return cos(v[0]); }, un(3, 4, -3, 3)));
  c.push_back(both("abs", [](const Vs& v) { return mul(abs(v[0]), v[0]); },
                   [](std::mt19937_64& g) { return std::vector<T>{away_from(randn(3, 4, g), 0)}; }));
  c.push_back(both("clamp", [](const Vs& v) { return mul(clamp(v[0], -0.5, 0.5), v[0]); },
                   [](std::mt19937_64& g) { return std::vector<T>{away_from(away_from(randn(3, 4, g), -0.5), 0.5)}; }));
  // Softplus beta 100: below the threshold (|beta x| < 15) and past it (beta x > 20).
  c.push_back(both("softplus/beta100", [](const Vs& v) { return softplus(v[0], 100.0, 20.0); }, un(3, 4, -0.15, 0.15)));
  c.push_back(both("softplus/past-threshold", [](const Vs& v) { return softplus(mul(v[0], v[0]), 100.0, 20.0); },
                   un(3, 4, 0.5, 0.9)));
  c.push_back(both("softplus/beta1", [](const Vs& v) { return softplus(v[0], 1.0, 20.0); }, un(3, 4, -3, 3)));
  c.push_back(both("softplus_grad", [](const Vs& v) { return softplus_grad(v[0], 100.0, 20.0); }, un(3, 4, -0.05, 0.05)));
}

// Products, layers, shape changes and reductions.
void add_structural_checks(std::vector<OpCheck>& c) {
  for (int ta = 0; ta < 2; ++ta)
    for (int tb = 0; tb < 2; ++tb) {
      const std::string tag = std::string(ta ? "T" : "N") + (tb ? "T" : "N");
      c.push_back(both("matmul/" + tag, [ta, tb](const Vs& v) { return matmul(v[0], v[1], ta, tb); },
                       [ta, tb](std::mt19937_64& g) {
                         return std::vector<T>{ta ? randn(4, 3, g) : randn(3, 4, g), tb ? randn(5, 4, g) : randn(4, 5, g)};
                       }));
    }
  c.push_back(both("linear", [](const Vs& v) { return linear(v[0], v[1], v[2]); },
                   [](std::mt19937_64& g) { return std::vector<T>{randn(3, 4, g), randn(5, 4, g), randn(1, 5, g)}; }));
  c.push_back(both("weight_norm", [](const Vs& v) { return weight_norm(v[0], v[1]); },
                   [](std::mt19937_64& g) { return std::vector<T>{randn(3, 1, g), randn(3, 4, g)}; }));
  c.push_back(both("concat_cols", [](const Vs& v) { return mul(concat_cols(Vs{v[0], v[1]}), concat_cols(Vs{v[1], v[0]})); },
                   bin(3, 2, 3, 2)));
  c.push_back(both("slice_cols", [](const Vs& v) { return square(slice_cols(v[0], 1, 2)); }, un(3, 4)));
  c.push_back(both("embed_cols", [](const Vs& v) { return square(embed_cols(v[0], 1, 5)); }, un(3, 2)));
  c.push_back(both("gather_rows", [](const Vs& v) { return square(gather_rows(v[0], {2, 0, 2, 1})); }, un(3, 4)));
  c.push_back(both("scatter_add_rows", [](const Vs& v) { return square(scatter_add_rows(v[0], {1, 0, 1, 3}, 4)); }, un(4, 3)));
  c.push_back(both("reshape", [](const Vs& v) { return square(reshape(v[0], 2, 6)); }, un(3, 4)));
  c.push_back(both("expand", [](const Vs& v) { return square(expand(v[0], 3, 4)); }, un(1, 4)));
  c.push_back(both("sum_to", [](const Vs& v) { return square(sum_to(v[0], 3, 1)); }, un(3, 4)));
  c.push_back(both("sum", [](const Vs& v) { return square(sum(v[0])); }, un(3, 4)));
  c.push_back(both("mean", [](const Vs& v) { return square(mean(v[0])); }, un(3, 4)));
  c.push_back(both("sum_cols", [](const Vs& v) { return square(sum_cols(v[0])); }, un(3, 4)));
  c.push_back(both("rowdot", [](const Vs& v) { return rowdot(v[0], v[1]); }, bin(3, 4, 3, 4)));
  c.push_back(both("rownorm", [](const Vs& v) { return rownorm(v[0]); }, un(3, 4)));
  for (int ex = 0; ex < 2; ++ex)
    for (int rev = 0; rev < 2; ++rev)
      c.push_back(both(std::string("cumsum_cols/") + (ex ? "excl" : "incl") + (rev ? "-rev" : ""),
                       [ex, rev](const Vs& v) { return square(cumsum_cols(v[0], ex, rev)); }, un(3, 4)));
  c.push_back(both("cumprod_excl_cols", [](const Vs& v) { return cumprod_excl_cols(v[0]); }, un(3, 4, 0.3, 1.0)));
  c.push_back(both("positional_encoding", [](const Vs& v) { return positional_encoding(v[0], 3); }, un(3, 3)));
}

void add_network_checks(std::vector<OpCheck>& c) {
  // Networks: the composite (generic ops, create_graph for grad_x) and the fused op (hand-derived backward).
  // The fused op's first-order check of [y, grad_x y] with respect to the weights is the check of its
  // exact second-order backward.
  for (float beta : {10.f, 100.f}) {
    const double ws = beta > 50 ? 0.15 : 0.6;
    const MlpSpec s = small_spec(beta, 1.5f);
    const std::string b = "/beta" + std::to_string(int(beta));
    c.push_back(both("composite_mlp" + b, mlp_fn(s, false, false), [s, ws](std::mt19937_64& g) { return mlp_inputs(s, g, ws); }));
    c.push_back(first_only("composite_mlp+grad_x" + b, mlp_fn(s, false, true),
                           [s, ws](std::mt19937_64& g) { return mlp_inputs(s, g, ws); }));
    c.push_back(first_only("fused_mlp" + b, mlp_fn(s, true, false), [s, ws](std::mt19937_64& g) { return mlp_inputs(s, g, ws); }));
    c.push_back(first_only("fused_mlp+grad_x" + b, mlp_fn(s, true, true),
                           [s, ws](std::mt19937_64& g) { return mlp_inputs(s, g, ws); }));
  }
  {
    // The Eikonal loss through the fused op: mean((|grad_x f| - 1)^2), with respect to x and the weights.
    const MlpSpec s = small_spec(100.f, 1.f);
    c.push_back(first_only("eikonal(fused_mlp)",
                           [s](const Vs& v) {
                             const Var<double> y = mlp_fn(s, true, true)(v);
                             const Var<double> g = slice_cols(y, s.d_out(), 3);
                             return mean(square(add_scalar(rownorm(g), -1.0)));
                           },
                           [s](std::mt19937_64& g) { return mlp_inputs(s, g, 0.15); }));
  }
}

std::vector<OpCheck> build_registry() {
  std::vector<OpCheck> c;
  add_elementwise_checks(c);
  add_structural_checks(c);
  add_network_checks(c);
  return c;
}

}  // namespace

const std::vector<OpCheck>& op_checks() {
  static const std::vector<OpCheck> registry = build_registry();
  return registry;
}

}  // namespace mneu::ad
