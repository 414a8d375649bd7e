#pragma once
// autodiff/ops.hpp: every op of the tape. Shapes are (rows x cols); "bcast" means either operand may be
// 1x1, 1xC (broadcast over rows) or Rx1 (broadcast over columns). The derivative of every op sits next
// to its forward in ops.cpp (one file, so a reader finds every gradient rule in one place).
#include <vector>

#include <mneu/autodiff/var.hpp>

namespace mneu::ad {

// Arithmetic (bcast).
template <class S> Var<S> add(const Var<S>& a, const Var<S>& b);
template <class S> Var<S> sub(const Var<S>& a, const Var<S>& b);
template <class S> Var<S> mul(const Var<S>& a, const Var<S>& b);
template <class S> Var<S> div(const Var<S>& a, const Var<S>& b);
template <class S> Var<S> scale(const Var<S>& a, S c);       // c * a
template <class S> Var<S> add_scalar(const Var<S>& a, S c);  // a + c
template <class S> Var<S> neg(const Var<S>& a);

// Elementwise functions.
template <class S> Var<S> exp(const Var<S>& a);
template <class S> Var<S> log(const Var<S>& a);
template <class S> Var<S> sqrt(const Var<S>& a);
template <class S> Var<S> square(const Var<S>& a);
template <class S> Var<S> sigmoid(const Var<S>& a);
template <class S> Var<S> relu(const Var<S>& a);
template <class S> Var<S> sin(const Var<S>& a);
template <class S> Var<S> cos(const Var<S>& a);
template <class S> Var<S> abs(const Var<S>& a);
// clamp(a, lo, hi): gradient 1 strictly inside [lo, hi], 0 where clamped (PyTorch passes 1 at the bounds).
template <class S> Var<S> clamp(const Var<S>& a, S lo, S hi);
// PyTorch's Softplus(beta, threshold): log(1 + exp(beta a)) / beta, or a itself where beta a > threshold.
template <class S> Var<S> softplus(const Var<S>& a, S beta, S threshold);
// Its derivative as an op of its own, so that second order is exact: sigmoid(beta a), 1 past the threshold.
template <class S> Var<S> softplus_grad(const Var<S>& a, S beta, S threshold);

// Linear algebra.
// op(A) op(B) with op = transpose when the flag is set.
template <class S> Var<S> matmul(const Var<S>& a, const Var<S>& b, bool ta = false, bool tb = false);
// x W^T + b: x (N x in), W (out x in), b (1 x out) or undefined.
template <class S> Var<S> linear(const Var<S>& x, const Var<S>& W, const Var<S>& b);
// Weight normalisation over output rows: W = g * v / ||v_row||, g (out x 1), v (out x in); no epsilon (NeuS).
template <class S> Var<S> weight_norm(const Var<S>& g, const Var<S>& v);

// Shape.
template <class S> Var<S> concat_cols(const std::vector<Var<S>>& parts);
template <class S> Var<S> slice_cols(const Var<S>& a, Eigen::Index c0, Eigen::Index n);
// The adjoint of slice_cols: a placed at column c0 of a zero matrix of `total` columns.
template <class S> Var<S> embed_cols(const Var<S>& a, Eigen::Index c0, Eigen::Index total);
template <class S> Var<S> gather_rows(const Var<S>& a, const std::vector<Eigen::Index>& idx);
// out (rows x C) with out[idx[i]] += a[i].
template <class S> Var<S> scatter_add_rows(const Var<S>& a, const std::vector<Eigen::Index>& idx,
                                           Eigen::Index rows);
template <class S> Var<S> reshape(const Var<S>& a, Eigen::Index rows, Eigen::Index cols);  // row-major
// Broadcast a (1x1, 1xC or Rx1) to rows x cols, and its adjoint: sum down to rows x cols.
template <class S> Var<S> expand(const Var<S>& a, Eigen::Index rows, Eigen::Index cols);
template <class S> Var<S> sum_to(const Var<S>& a, Eigen::Index rows, Eigen::Index cols);

// Reductions.
template <class S> Var<S> sum(const Var<S>& a);       // 1 x 1
template <class S> Var<S> mean(const Var<S>& a);      // 1 x 1
template <class S> Var<S> sum_cols(const Var<S>& a);  // R x 1: sum of each row
template <class S> Var<S> rowdot(const Var<S>& a, const Var<S>& b);  // R x 1
template <class S> Var<S> rownorm(const Var<S>& a);                  // R x 1, sqrt(rowdot(a, a))
// Cumulative sum along each row; exclusive starts at 0; reverse runs from the last column.
template <class S> Var<S> cumsum_cols(const Var<S>& a, bool exclusive, bool reverse);
// Exclusive cumulative product along each row, a > 0 (transmittance): exp(cumsum_excl(log a)).
template <class S> Var<S> cumprod_excl_cols(const Var<S>& a);

// Operators.
template <class S> Var<S> operator+(const Var<S>& a, const Var<S>& b) { return add(a, b); }
template <class S> Var<S> operator-(const Var<S>& a, const Var<S>& b) { return sub(a, b); }
template <class S> Var<S> operator*(const Var<S>& a, const Var<S>& b) { return mul(a, b); }
template <class S> Var<S> operator/(const Var<S>& a, const Var<S>& b) { return div(a, b); }
template <class S> Var<S> operator-(const Var<S>& a) { return neg(a); }
template <class S> Var<S> operator*(const Var<S>& a, S c) { return scale(a, c); }
template <class S> Var<S> operator*(S c, const Var<S>& a) { return scale(a, c); }
template <class S> Var<S> operator+(const Var<S>& a, S c) { return add_scalar(a, c); }
template <class S> Var<S> operator-(const Var<S>& a, S c) { return add_scalar(a, -c); }

}  // namespace mneu::ad
