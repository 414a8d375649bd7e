#include <mneu/mesh/chamfer.hpp>

#include <memory>
#include <string>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

using ad::Var;
using Eigen::Index;

namespace {

constexpr std::size_t kSumChunk = 4096;  // rows per partial sum (fixed: the value is thread-count independent)

template <class S>
void check_set(const Var<S>& X, const char* what) {
  if (!X.defined()) throw Error("chamfer", what, "undefined point set");
  if (X.rows() == 0) throw Error("chamfer", what, "empty point set (the Chamfer distance needs points on both sides)");
  if (X.cols() != 3)
    throw Error("chamfer", what, "expected #points x 3, got " + std::to_string(X.rows()) + " x " + std::to_string(X.cols()));
}

// Squared distances |x_i - y_{nn[i]}|^2 in double, written to d2 (as S) and summed per fixed chunk,
// partials added in chunk order.
template <class S>
double matched_sq_sum(const Tensor<S>& X, const Tensor<S>& Y, const std::vector<Index>& nn, std::vector<S>& d2) {
  const std::size_t n = std::size_t(X.rows());
  std::vector<double> part(num_chunks(n, kSumChunk), 0.0);
  parallel_chunks(n, kSumChunk, [&](std::size_t b, std::size_t e, std::size_t c) {
    double acc = 0;
    for (std::size_t i = b; i < e; ++i) {
      const S* x = X.data() + 3 * i;
      const S* y = Y.data() + 3 * nn[i];
      const double dx = double(x[0]) - double(y[0]), dy = double(x[1]) - double(y[1]), dz = double(x[2]) - double(y[2]);
      const double d = dx * dx + dy * dy + dz * dz;
      d2[i] = S(d);
      acc += d;
    }
    part[c] = acc;
  });
  double s = 0;
  for (double p : part) s += p;
  return s;
}

template <class S>
Var<S> chamfer_impl(const Var<S>& P, const Var<S>& Q, const KdTree<S>& q_tree, ChamferReduction r,
                    ChamferInfo<S>* info) {
  const KdTree<S> p_tree(P.value(), "chamfer P");
  auto p_to_q = std::make_shared<std::vector<Index>>();
  auto q_to_p = std::make_shared<std::vector<Index>>();
  ChamferInfo<S> local;
  ChamferInfo<S>& I = info ? *info : local;
  q_tree.nearest(p_tree, *p_to_q, I.d2_p);  // queries in the other tree's leaf order (locality)
  p_tree.nearest(q_tree, *q_to_p, I.d2_q);
  I.sum_p = matched_sq_sum(P.value(), Q.value(), *p_to_q, I.d2_p);
  I.sum_q = matched_sq_sum(Q.value(), P.value(), *q_to_p, I.d2_q);
  if (info) {
    info->p_to_q = *p_to_q;
    info->q_to_p = *q_to_p;
  }

  const Index N = P.rows(), M = Q.rows();
  const double w1 = r == ChamferReduction::Mean ? 1.0 / double(N) : 1.0;
  const double w2 = r == ChamferReduction::Mean ? 1.0 / double(M) : 1.0;
  Tensor<S> v(1, 1);
  v(0, 0) = S(w1 * I.sum_p + w2 * I.sum_q);

  // Backward (argmins fixed): with r_p = x - y*(x) (#P x 3) and r_q = y - x*(y) (#Q x 3),
  //   dP = 2 w1 g r_p - scatter_{q_to_p}(2 w2 g r_q),   dQ = 2 w2 g r_q - scatter_{p_to_q}(2 w1 g r_p).
  // Written with tape ops, so create_graph records it (second order, argmins held fixed).
  return ad::make_op<S>(
      "chamfer", std::move(v), {P, Q},
      [p_to_q, q_to_p, w1, w2, N, M](const Var<S>& g, const Var<S>&, const std::vector<Var<S>>& in) {
        const Var<S> rp = ad::sub(in[0], ad::gather_rows(in[1], *p_to_q));
        const Var<S> rq = ad::sub(in[1], ad::gather_rows(in[0], *q_to_p));
        const Var<S> gp = ad::mul(rp, ad::scale(g, S(2 * w1)));  // d/dx of w1 |x - y*|^2, times g
        const Var<S> gq = ad::mul(rq, ad::scale(g, S(2 * w2)));
        std::vector<Var<S>> out(2);
        if (in[0].requires_grad()) out[0] = ad::sub(gp, ad::scatter_add_rows(gq, *q_to_p, N));
        if (in[1].requires_grad()) out[1] = ad::sub(gq, ad::scatter_add_rows(gp, *p_to_q, M));
        return out;
      });
}

}  // namespace

template <class S>
Var<S> chamfer(const Var<S>& P, const Var<S>& Q, ChamferReduction r, ChamferInfo<S>* info) {
  check_set(P, "P");
  check_set(Q, "Q");
  const KdTree<S> q_tree(Q.value(), "chamfer Q");
  return chamfer_impl(P, Q, q_tree, r, info);
}

template <class S>
Var<S> chamfer(const Var<S>& P, const Var<S>& Q, const KdTree<S>& q_tree, ChamferReduction r, ChamferInfo<S>* info) {
  check_set(P, "P");
  check_set(Q, "Q");
  if (q_tree.size() != Q.rows() || !(q_tree.points().array() == Q.value().array()).all())
    throw Error("chamfer", "Q", "the prebuilt tree was built on other points (" + std::to_string(q_tree.size()) +
                                    " points, Q has " + std::to_string(Q.rows()) + ")");
  return chamfer_impl(P, Q, q_tree, r, info);
}

template <class S>
Var<S> eikonal_loss(const Var<S>& grad) {
  if (!grad.defined() || grad.rows() == 0 || grad.cols() == 0)
    throw Error("eikonal_loss", "", "needs a non-empty N x D gradient");
  const Index N = grad.rows();
  const Var<S> sq = ad::rowdot(grad, grad);  // |g|^2, N x 1
  // Rows with |g|^2 == 0: loss 1, zero subgradient (sqrt' would be 1/0). NaN rows stay in, so NaN shows.
  std::vector<Index> live;
  live.reserve(std::size_t(N));
  for (Index i = 0; i < N; ++i)
    if (!(sq.value()(i, 0) == S(0))) live.push_back(i);
  const S dead = S(N - Index(live.size()));
  if (live.empty()) return ad::scalar<S>(S(1));
  const Var<S> s = Index(live.size()) == N ? sq : ad::gather_rows(sq, live);
  const Var<S> dev = ad::add_scalar(ad::sqrt(s), S(-1));  // |g| - 1
  return ad::add_scalar(ad::scale(ad::sum(ad::square(dev)), S(1) / S(N)), dead / S(N));
}

#define MNEU_CHAMFER_INSTANTIATE(S)                                                                          \
  template Var<S> chamfer(const Var<S>&, const Var<S>&, ChamferReduction, ChamferInfo<S>*);                 \
  template Var<S> chamfer(const Var<S>&, const Var<S>&, const KdTree<S>&, ChamferReduction, ChamferInfo<S>*); \
  template Var<S> eikonal_loss(const Var<S>&);

MNEU_CHAMFER_INSTANTIATE(float)
MNEU_CHAMFER_INSTANTIATE(double)

}  // namespace mneu
