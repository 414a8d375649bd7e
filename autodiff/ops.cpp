// autodiff/ops.cpp: forward and backward of every op, side by side.
//
// Each op is one block: compute the value, then the rule mapping the output adjoint g to input adjoints,
// written with ops of this file so that backward with create_graph records itself (second order).
#include <mneu/autodiff/ops.hpp>

#include <cmath>
#include <string>

#include <mneu/autodiff/gemm.hpp>
#include <mneu/core/error.hpp>

namespace mneu::ad {

using Eigen::Index;

namespace {

std::string shape_str(Index r, Index c) { return "(" + std::to_string(r) + " x " + std::to_string(c) + ")"; }

// Broadcast result size of a and b, or an error naming the op and both shapes.
template <class S>
void bcast_shape(const char* op, const Tensor<S>& a, const Tensor<S>& b, Index& r, Index& c) {
  auto dim = [&](Index x, Index y, Index& out) {
    if (x == y || y == 1) out = x;
    else if (x == 1) out = y;
    else
      throw Error(std::string(op) + ": shapes " + shape_str(a.rows(), a.cols()) + " and " +
                  shape_str(b.rows(), b.cols()) + " do not broadcast");
  };
  dim(a.rows(), b.rows(), r);
  dim(a.cols(), b.cols(), c);
}

template <class S>
Tensor<S> broadcast_to(const Tensor<S>& a, Index r, Index c) {
  if (a.rows() == r && a.cols() == c) return a;
  return a.replicate(r / a.rows(), c / a.cols());
}

// Elementwise binary with broadcasting; f works on Eigen arrays. A row vector (1 x C) or column vector
// (R x 1) second operand is applied row- or column-wise without materialising the broadcast.
template <class S, class F>
Tensor<S> bcast_apply(const char* op, const Tensor<S>& a, const Tensor<S>& b, F f) {
  Index r, c;
  bcast_shape(op, a, b, r, c);
  if (a.rows() == r && a.cols() == c && b.rows() == r && b.cols() == c) return f(a.array(), b.array()).matrix();
  if (a.rows() == r && a.cols() == c) {
    if (b.size() == 1) return f(a.array(), Tensor<S>::Constant(r, c, b(0, 0)).array()).matrix();
    Tensor<S> out(r, c);
    if (b.rows() == 1) {
      const auto brow = b.row(0).array();
      for (Index i = 0; i < r; ++i) out.row(i) = f(a.row(i).array(), brow).matrix();
    } else {
      for (Index i = 0; i < r; ++i) out.row(i) = f(a.row(i).array(), Eigen::Array<S, 1, Eigen::Dynamic>::Constant(c, b(i, 0))).matrix();
    }
    return out;
  }
  const Tensor<S> A = broadcast_to(a, r, c), B = broadcast_to(b, r, c);
  return f(A.array(), B.array()).matrix();
}

// Adjoint of a broadcast operand: sum the adjoint down to the operand's shape.
template <class S>
Var<S> unbroadcast(const Var<S>& g, const Var<S>& x) {
  if (g.rows() == x.rows() && g.cols() == x.cols()) return g;
  return sum_to(g, x.rows(), x.cols());
}

template <class S>
Var<S> mask_const(Tensor<S> m) { return constant(std::move(m)); }

}  // namespace

// ---- arithmetic ------------------------------------------------------------------------------------

template <class S>
Var<S> add(const Var<S>& a, const Var<S>& b) {
  auto v = bcast_apply<S>("add", a.value(), b.value(), [](const auto& x, const auto& y) { return (x + y); });
  return make_op<S>("add", std::move(v), {a, b}, [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
    return std::vector<Var<S>>{unbroadcast(g, in[0]), unbroadcast(g, in[1])};
  });
}

template <class S>
Var<S> sub(const Var<S>& a, const Var<S>& b) {
  auto v = bcast_apply<S>("sub", a.value(), b.value(), [](const auto& x, const auto& y) { return (x - y); });
  return make_op<S>("sub", std::move(v), {a, b}, [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
    return std::vector<Var<S>>{unbroadcast(g, in[0]), unbroadcast(neg(g), in[1])};
  });
}

template <class S>
Var<S> mul(const Var<S>& a, const Var<S>& b) {
  auto v = bcast_apply<S>("mul", a.value(), b.value(), [](const auto& x, const auto& y) { return (x * y); });
  // d(ab) = b da + a db
  return make_op<S>("mul", std::move(v), {a, b}, [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
    std::vector<Var<S>> r(2);
    if (in[0].requires_grad()) r[0] = unbroadcast(mul(g, in[1]), in[0]);
    if (in[1].requires_grad()) r[1] = unbroadcast(mul(g, in[0]), in[1]);
    return r;
  });
}

template <class S>
Var<S> div(const Var<S>& a, const Var<S>& b) {
  auto v = bcast_apply<S>("div", a.value(), b.value(), [](const auto& x, const auto& y) { return (x / y); });
  // d(a/b) = da / b - a db / b^2 = da / b - out db / b
  return make_op<S>("div", std::move(v), {a, b}, [](const Var<S>& g, const Var<S>& out, const std::vector<Var<S>>& in) {
    std::vector<Var<S>> r(2);
    const Var<S> gb = div(g, in[1]);
    if (in[0].requires_grad()) r[0] = unbroadcast(gb, in[0]);
    if (in[1].requires_grad()) r[1] = unbroadcast(neg(mul(gb, out)), in[1]);
    return r;
  });
}

template <class S>
Var<S> scale(const Var<S>& a, S c) {
  return make_op<S>("scale", Tensor<S>(a.value() * c), {a},
                    [c](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
                      return std::vector<Var<S>>{scale(g, c)};
                    });
}

template <class S>
Var<S> add_scalar(const Var<S>& a, S c) {
  return make_op<S>("add_scalar", Tensor<S>(a.value().array() + c), {a},
                    [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) { return std::vector<Var<S>>{g}; });
}

template <class S>
Var<S> neg(const Var<S>& a) {
  return make_op<S>("neg", Tensor<S>(-a.value()), {a},
                    [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) { return std::vector<Var<S>>{neg(g)}; });
}

// ---- elementwise functions -------------------------------------------------------------------------

template <class S>
Var<S> exp(const Var<S>& a) {
  // d exp(a) = exp(a) da
  return make_op<S>("exp", Tensor<S>(a.value().array().exp()), {a},
                    [](const Var<S>& g, const Var<S>& out, const std::vector<Var<S>>&) {
                      return std::vector<Var<S>>{mul(g, out)};
                    });
}

template <class S>
Var<S> log(const Var<S>& a) {
  // d log(a) = da / a
  return make_op<S>("log", Tensor<S>(a.value().array().log()), {a},
                    [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
                      return std::vector<Var<S>>{div(g, in[0])};
                    });
}

template <class S>
Var<S> sqrt(const Var<S>& a) {
  // d sqrt(a) = da / (2 sqrt(a))
  return make_op<S>("sqrt", Tensor<S>(a.value().array().sqrt()), {a},
                    [](const Var<S>& g, const Var<S>& out, const std::vector<Var<S>>&) {
                      return std::vector<Var<S>>{div(scale(g, S(0.5)), out)};
                    });
}

template <class S>
Var<S> square(const Var<S>& a) {
  // d a^2 = 2 a da
  return make_op<S>("square", Tensor<S>(a.value().array().square()), {a},
                    [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
                      return std::vector<Var<S>>{mul(g, scale(in[0], S(2)))};
                    });
}

template <class S>
Var<S> sigmoid(const Var<S>& a) {
  // d s(a) = s (1 - s) da
  Tensor<S> v = (S(1) / (S(1) + (-a.value().array()).exp())).matrix();
  return make_op<S>("sigmoid", std::move(v), {a}, [](const Var<S>& g, const Var<S>& out, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{mul(g, sub(out, square(out)))};
  });
}

template <class S>
Var<S> relu(const Var<S>& a) {
  // d relu(a) = [a > 0] da (0 at a = 0, as PyTorch)
  Tensor<S> m = (a.value().array() > S(0)).template cast<S>().matrix();
  Tensor<S> v = a.value().cwiseMax(S(0));
  return make_op<S>("relu", std::move(v), {a}, [m = std::move(m)](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{mul(g, mask_const<S>(m))};
  });
}

template <class S>
Var<S> sin(const Var<S>& a) {
  return make_op<S>("sin", Tensor<S>(a.value().array().sin()), {a},
                    [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
                      return std::vector<Var<S>>{mul(g, cos(in[0]))};
                    });
}

template <class S>
Var<S> cos(const Var<S>& a) {
  return make_op<S>("cos", Tensor<S>(a.value().array().cos()), {a},
                    [](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
                      return std::vector<Var<S>>{neg(mul(g, sin(in[0])))};
                    });
}

template <class S>
Var<S> abs(const Var<S>& a) {
  Tensor<S> sgn = a.value().array().sign().matrix();
  return make_op<S>("abs", Tensor<S>(a.value().cwiseAbs()), {a},
                    [sgn = std::move(sgn)](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
                      return std::vector<Var<S>>{mul(g, mask_const<S>(sgn))};
                    });
}

template <class S>
Var<S> clamp(const Var<S>& a, S lo, S hi) {
  Tensor<S> m = ((a.value().array() > lo) && (a.value().array() < hi)).template cast<S>().matrix();
  Tensor<S> v = a.value().cwiseMax(lo).cwiseMin(hi);
  return make_op<S>("clamp", std::move(v), {a}, [m = std::move(m)](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{mul(g, mask_const<S>(m))};
  });
}

template <class S>
Var<S> softplus(const Var<S>& a, S beta, S threshold) {
  // PyTorch: beta a > threshold ? a : log1p(exp(beta a)) / beta. Derivative: softplus_grad (an op, so that
  // the second derivative beta s (1 - s) is exact rather than dropped).
  Tensor<S> v(a.rows(), a.cols());
  const S* x = a.value().data();
  S* y = v.data();
  for (Index i = 0; i < v.size(); ++i) {
    const S z = beta * x[i];
    y[i] = z > threshold ? x[i] : std::log1p(std::exp(z)) / beta;
  }
  return make_op<S>("softplus", std::move(v), {a}, [beta, threshold](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
    return std::vector<Var<S>>{mul(g, softplus_grad(in[0], beta, threshold))};
  });
}

template <class S>
Var<S> softplus_grad(const Var<S>& a, S beta, S threshold) {
  // s = sigmoid(beta a) below the threshold, 1 above; d s / da = beta s (1 - s) below, 0 above.
  Tensor<S> v(a.rows(), a.cols());
  Tensor<S> below(a.rows(), a.cols());
  const S* x = a.value().data();
  for (Index i = 0; i < v.size(); ++i) {
    const S z = beta * x[i];
    const bool b = !(z > threshold);
    below.data()[i] = b ? S(1) : S(0);
    v.data()[i] = b ? S(1) / (S(1) + std::exp(-z)) : S(1);
  }
  return make_op<S>("softplus_grad", std::move(v), {a},
                    [beta, below = std::move(below)](const Var<S>& g, const Var<S>& out, const std::vector<Var<S>>&) {
                      // beta * s * (1 - s) * [below]; s here is `out` (recorded, so third order works too).
                      const Var<S> ds = mul(scale(sub(out, square(out)), beta), mask_const<S>(below));
                      return std::vector<Var<S>>{mul(g, ds)};
                    });
}

// ---- linear algebra --------------------------------------------------------------------------------

template <class S>
Var<S> matmul(const Var<S>& a, const Var<S>& b, bool ta, bool tb) {
  Tensor<S> c;
  gemm(c, a.value(), ta, b.value(), tb);
  // C = A' B' with A' = op(A), B' = op(B): dA' = G B'^T, dB' = A'^T G; transposed back where op = T.
  return make_op<S>("matmul", std::move(c), {a, b}, [ta, tb](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
    std::vector<Var<S>> r(2);
    if (in[0].requires_grad()) r[0] = ta ? matmul(in[1], g, tb, true) : matmul(g, in[1], false, !tb);
    if (in[1].requires_grad()) r[1] = tb ? matmul(g, in[0], true, ta) : matmul(in[0], g, !ta, false);
    return r;
  });
}

template <class S>
Var<S> linear(const Var<S>& x, const Var<S>& W, const Var<S>& b) {
  Var<S> y = matmul(x, W, false, true);
  return b.defined() ? add(y, b) : y;
}

template <class S>
Var<S> weight_norm(const Var<S>& g, const Var<S>& v) {
  // W = v * (g / ||v_row||): composed of recorded ops, so d/dg and d/dv (first and second order) are exact.
  if (g.rows() != v.rows() || g.cols() != 1)
    throw Error("weight_norm: g must be (out x 1) for v " + shape_str(v.rows(), v.cols()) + ", got " +
                shape_str(g.rows(), g.cols()));
  return mul(v, div(g, rownorm(v)));
}

// ---- shape -----------------------------------------------------------------------------------------

template <class S>
Var<S> concat_cols(const std::vector<Var<S>>& parts) {
  if (parts.empty()) throw Error("concat_cols: no inputs");
  const Index r = parts[0].rows();
  Index c = 0;
  for (const auto& p : parts) {
    if (p.rows() != r) throw Error("concat_cols: row counts differ (" + std::to_string(r) + " vs " + std::to_string(p.rows()) + ")");
    c += p.cols();
  }
  Tensor<S> v(r, c);
  std::vector<Index> off;
  Index o = 0;
  for (const auto& p : parts) {
    v.middleCols(o, p.cols()) = p.value();
    off.push_back(o);
    o += p.cols();
  }
  return make_op<S>("concat_cols", std::move(v), parts, [off](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
    std::vector<Var<S>> r(in.size());
    for (std::size_t i = 0; i < in.size(); ++i)
      if (in[i].requires_grad()) r[i] = slice_cols(g, off[i], in[i].cols());
    return r;
  });
}

template <class S>
Var<S> slice_cols(const Var<S>& a, Index c0, Index n) {
  if (c0 < 0 || n < 0 || c0 + n > a.cols())
    throw Error("slice_cols: columns [" + std::to_string(c0) + ", " + std::to_string(c0 + n) + ") outside " +
                std::to_string(a.cols()));
  const Index total = a.cols();
  return make_op<S>("slice_cols", Tensor<S>(a.value().middleCols(c0, n)), {a},
                    [c0, total](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
                      return std::vector<Var<S>>{embed_cols(g, c0, total)};
                    });
}

template <class S>
Var<S> embed_cols(const Var<S>& a, Index c0, Index total) {
  Tensor<S> v = Tensor<S>::Zero(a.rows(), total);
  v.middleCols(c0, a.cols()) = a.value();
  const Index n = a.cols();
  return make_op<S>("embed_cols", std::move(v), {a}, [c0, n](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{slice_cols(g, c0, n)};
  });
}

template <class S>
Var<S> gather_rows(const Var<S>& a, const std::vector<Index>& idx) {
  Tensor<S> v(Index(idx.size()), a.cols());
  for (std::size_t i = 0; i < idx.size(); ++i) {
    if (idx[i] < 0 || idx[i] >= a.rows())
      throw Error("gather_rows: index " + std::to_string(idx[i]) + " outside " + std::to_string(a.rows()) + " rows");
    v.row(Index(i)) = a.value().row(idx[i]);
  }
  const Index rows = a.rows();
  return make_op<S>("gather_rows", std::move(v), {a}, [idx, rows](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{scatter_add_rows(g, idx, rows)};
  });
}

template <class S>
Var<S> scatter_add_rows(const Var<S>& a, const std::vector<Index>& idx, Index rows) {
  if (Index(idx.size()) != a.rows()) throw Error("scatter_add_rows: need one index per row");
  Tensor<S> v = Tensor<S>::Zero(rows, a.cols());
  for (std::size_t i = 0; i < idx.size(); ++i) {
    if (idx[i] < 0 || idx[i] >= rows)
      throw Error("scatter_add_rows: index " + std::to_string(idx[i]) + " outside " + std::to_string(rows) + " rows");
    v.row(idx[i]) += a.value().row(Index(i));
  }
  return make_op<S>("scatter_add_rows", std::move(v), {a}, [idx](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{gather_rows(g, idx)};
  });
}

template <class S>
Var<S> reshape(const Var<S>& a, Index rows, Index cols) {
  if (rows * cols != a.value().size())
    throw Error("reshape: " + shape_str(a.rows(), a.cols()) + " cannot become " + shape_str(rows, cols));
  Tensor<S> v = Eigen::Map<const Tensor<S>>(a.value().data(), rows, cols);
  const Index r0 = a.rows(), c0 = a.cols();
  return make_op<S>("reshape", std::move(v), {a}, [r0, c0](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{reshape(g, r0, c0)};
  });
}

template <class S>
Var<S> expand(const Var<S>& a, Index rows, Index cols) {
  if ((a.rows() != rows && a.rows() != 1) || (a.cols() != cols && a.cols() != 1))
    throw Error("expand: " + shape_str(a.rows(), a.cols()) + " cannot broadcast to " + shape_str(rows, cols));
  const Index r0 = a.rows(), c0 = a.cols();
  return make_op<S>("expand", broadcast_to(a.value(), rows, cols), {a},
                    [r0, c0](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
                      return std::vector<Var<S>>{sum_to(g, r0, c0)};
                    });
}

template <class S>
Var<S> sum_to(const Var<S>& a, Index rows, Index cols) {
  Tensor<S> v;
  if (rows == a.rows() && cols == a.cols()) v = a.value();
  else if (rows == 1 && cols == 1) v = Tensor<S>::Constant(1, 1, a.value().sum());
  else if (rows == 1 && cols == a.cols()) v = a.value().colwise().sum();
  else if (cols == 1 && rows == a.rows()) v = a.value().rowwise().sum();
  else throw Error("sum_to: " + shape_str(a.rows(), a.cols()) + " cannot reduce to " + shape_str(rows, cols));
  const Index r0 = a.rows(), c0 = a.cols();
  return make_op<S>("sum_to", std::move(v), {a}, [r0, c0](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{expand(g, r0, c0)};
  });
}

// ---- reductions ------------------------------------------------------------------------------------

template <class S>
Var<S> sum(const Var<S>& a) { return sum_to(a, 1, 1); }

template <class S>
Var<S> mean(const Var<S>& a) {
  const Index n = a.value().size();
  if (n == 0) throw Error("mean: empty tensor");
  return scale(sum_to(a, 1, 1), S(1) / S(n));
}

template <class S>
Var<S> sum_cols(const Var<S>& a) { return sum_to(a, a.rows(), 1); }

template <class S>
Var<S> rowdot(const Var<S>& a, const Var<S>& b) { return sum_cols(mul(a, b)); }

template <class S>
Var<S> rownorm(const Var<S>& a) { return sqrt(rowdot(a, a)); }

template <class S>
Var<S> cumsum_cols(const Var<S>& a, bool exclusive, bool reverse) {
  Tensor<S> v(a.rows(), a.cols());
  const Index C = a.cols();
  for (Index r = 0; r < a.rows(); ++r) {
    S acc = 0;
    for (Index k = 0; k < C; ++k) {
      const Index c = reverse ? C - 1 - k : k;
      if (exclusive) {
        v(r, c) = acc;
        acc += a.value()(r, c);
      } else {
        acc += a.value()(r, c);
        v(r, c) = acc;
      }
    }
  }
  // out_c = sum_{k before c} a_k, so d a_k = sum_{c after k} g_c: the same cumsum run the other way.
  return make_op<S>("cumsum_cols", std::move(v), {a}, [exclusive, reverse](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>&) {
    return std::vector<Var<S>>{cumsum_cols(g, exclusive, !reverse)};
  });
}

template <class S>
Var<S> cumprod_excl_cols(const Var<S>& a) { return exp(cumsum_cols(log(a), true, false)); }

// ---- instantiation ---------------------------------------------------------------------------------

#define MNEU_OPS_INSTANTIATE(S)                                                                   \
  template Var<S> add(const Var<S>&, const Var<S>&);                                              \
  template Var<S> sub(const Var<S>&, const Var<S>&);                                              \
  template Var<S> mul(const Var<S>&, const Var<S>&);                                              \
  template Var<S> div(const Var<S>&, const Var<S>&);                                              \
  template Var<S> scale(const Var<S>&, S);                                                        \
  template Var<S> add_scalar(const Var<S>&, S);                                                   \
  template Var<S> neg(const Var<S>&);                                                             \
  template Var<S> exp(const Var<S>&);                                                             \
  template Var<S> log(const Var<S>&);                                                             \
  template Var<S> sqrt(const Var<S>&);                                                            \
  template Var<S> square(const Var<S>&);                                                          \
  template Var<S> sigmoid(const Var<S>&);                                                         \
  template Var<S> relu(const Var<S>&);                                                            \
  template Var<S> sin(const Var<S>&);                                                             \
  template Var<S> cos(const Var<S>&);                                                             \
  template Var<S> abs(const Var<S>&);                                                             \
  template Var<S> clamp(const Var<S>&, S, S);                                                     \
  template Var<S> softplus(const Var<S>&, S, S);                                                  \
  template Var<S> softplus_grad(const Var<S>&, S, S);                                             \
  template Var<S> matmul(const Var<S>&, const Var<S>&, bool, bool);                               \
  template Var<S> linear(const Var<S>&, const Var<S>&, const Var<S>&);                            \
  template Var<S> weight_norm(const Var<S>&, const Var<S>&);                                      \
  template Var<S> concat_cols(const std::vector<Var<S>>&);                                        \
  template Var<S> slice_cols(const Var<S>&, Index, Index);                                        \
  template Var<S> embed_cols(const Var<S>&, Index, Index);                                        \
  template Var<S> gather_rows(const Var<S>&, const std::vector<Index>&);                          \
  template Var<S> scatter_add_rows(const Var<S>&, const std::vector<Index>&, Index);              \
  template Var<S> reshape(const Var<S>&, Index, Index);                                           \
  template Var<S> expand(const Var<S>&, Index, Index);                                            \
  template Var<S> sum_to(const Var<S>&, Index, Index);                                            \
  template Var<S> sum(const Var<S>&);                                                             \
  template Var<S> mean(const Var<S>&);                                                            \
  template Var<S> sum_cols(const Var<S>&);                                                        \
  template Var<S> rowdot(const Var<S>&, const Var<S>&);                                           \
  template Var<S> rownorm(const Var<S>&);                                                         \
  template Var<S> cumsum_cols(const Var<S>&, bool, bool);                                         \
  template Var<S> cumprod_excl_cols(const Var<S>&);

MNEU_OPS_INSTANTIATE(float)
MNEU_OPS_INSTANTIATE(double)

}  // namespace mneu::ad
