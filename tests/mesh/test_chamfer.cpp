#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/gradcheck.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/mesh/chamfer.hpp>
#include <mneu/mesh/kdtree.hpp>

namespace test_chamfer {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using ad::Var;

namespace {

template <class S>
Tensor<S> random_points(Eigen::Index n, unsigned seed, double lo = -1, double hi = 1) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(lo, hi);
  Tensor<S> x(n, 3);
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = S(u(rng));
  return x;
}

struct Brute {
  std::vector<Eigen::Index> nn;  // nearest of each row of X in Y
  std::vector<double> d2;        // its squared distance
  double margin = std::numeric_limits<double>::infinity();  // min over rows of (second - first) d2
};

Brute brute_nn(const Tensor<double>& X, const Tensor<double>& Y) {
  Brute b;
  for (Eigen::Index i = 0; i < X.rows(); ++i) {
    double best = INFINITY, second = INFINITY;
    Eigen::Index bi = -1;
    for (Eigen::Index j = 0; j < Y.rows(); ++j) {
      const double d = (X.row(i) - Y.row(j)).squaredNorm();
      if (d < best) {
        second = best;
        best = d;
        bi = j;
      } else if (d < second) {
        second = d;
      }
    }
    b.nn.push_back(bi);
    b.d2.push_back(best);
    b.margin = std::min(b.margin, second - best);
  }
  return b;
}

double brute_chamfer(const Tensor<double>& P, const Tensor<double>& Q, ChamferReduction r) {
  const Brute a = brute_nn(P, Q), b = brute_nn(Q, P);
  double sa = 0, sb = 0;
  for (double d : a.d2) sa += d;
  for (double d : b.d2) sb += d;
  if (r == ChamferReduction::Mean) return sa / double(P.rows()) + sb / double(Q.rows());
  return sa + sb;
}

template <class S>
bool same_bytes(const Tensor<S>& a, const Tensor<S>& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(S) * std::size_t(a.size())) == 0;
}

}  // namespace

TEST_CASE("k-d tree nearest, knn and radius agree with brute force") {
  const auto P = random_points<double>(500, 1);
  const auto Q = random_points<double>(200, 2);
  const KdTree<double> tree(P);
  std::vector<Eigen::Index> idx;
  std::vector<double> d2;
  tree.nearest(Q, idx, d2);
  const Brute b = brute_nn(Q, P);
  for (Eigen::Index i = 0; i < Q.rows(); ++i) {
    CHECK(idx[std::size_t(i)] == b.nn[std::size_t(i)]);
    CHECK(d2[std::size_t(i)] == doctest::Approx(b.d2[std::size_t(i)]).epsilon(1e-12));
  }
  // Querying with a tree (its leaf order) gives the same answers, indexed by the query rows.
  std::vector<Eigen::Index> idx2;
  std::vector<double> d22;
  tree.nearest(KdTree<double>(Q), idx2, d22);
  CHECK(idx2 == idx);
  CHECK(d22 == d2);
  // k nearest come out sorted and equal the k smallest brute-force distances.
  Eigen::Index ki[5];
  double kd[5];
  REQUIRE(tree.knn(Q.row(0).data(), 5, ki, kd) == 5);
  std::vector<double> all;
  for (Eigen::Index j = 0; j < P.rows(); ++j) all.push_back((Q.row(0) - P.row(j)).squaredNorm());
  std::sort(all.begin(), all.end());
  for (int k = 0; k < 5; ++k) CHECK(kd[k] == doctest::Approx(all[std::size_t(k)]).epsilon(1e-12));
  const auto within = tree.radius(Q.row(0).data(), 0.4);
  std::size_t expect = 0;
  for (double d : all) expect += d < 0.16;
  CHECK(within.size() == expect);
  for (std::size_t k = 1; k < within.size(); ++k) CHECK(within[k - 1].second <= within[k].second);
}

TEST_CASE("k-d tree rejects non-finite points and queries") {
  auto P = random_points<float>(10, 3);
  P(4, 1) = std::numeric_limits<float>::quiet_NaN();
  CHECK_THROWS_AS(KdTree<float>{P}, Error);
  const KdTree<float> ok(random_points<float>(10, 4));
  Tensor<float> q = random_points<float>(3, 5);
  q(2, 0) = std::numeric_limits<float>::infinity();
  std::vector<Eigen::Index> idx;
  std::vector<float> d2;
  CHECK_THROWS_AS(ok.nearest(q, idx, d2), Error);
  CHECK_THROWS_AS(KdTree<float>().nearest(q, idx, d2), Error);
}

TEST_CASE("chamfer equals the brute-force O(NM) sum, for both reductions") {
  const auto P = random_points<double>(37, 11);
  const auto Q = random_points<double>(23, 12, -0.5, 1.5);
  for (auto r : {ChamferReduction::Sum, ChamferReduction::Mean}) {
    ChamferInfo<double> info;
    const double v = chamfer(ad::constant(Tensor<double>(P)), ad::constant(Tensor<double>(Q)), r, &info).item();
    CHECK(v == doctest::Approx(brute_chamfer(P, Q, r)).epsilon(1e-13));
    const Brute a = brute_nn(P, Q), b = brute_nn(Q, P);
    CHECK(info.p_to_q == a.nn);
    CHECK(info.q_to_p == b.nn);
    for (std::size_t i = 0; i < a.d2.size(); ++i) CHECK(info.d2_p[i] == doctest::Approx(a.d2[i]).epsilon(1e-13));
    for (std::size_t i = 0; i < b.d2.size(); ++i) CHECK(info.d2_q[i] == doctest::Approx(b.d2[i]).epsilon(1e-13));
  }
  // Hand-made: P = {0, (2,0,0)}, Q = {(0,1,0)}: P->Q 1 + 5, Q->P 1; mean 6/2 + 1/1.
  Tensor<double> p(2, 3), q(1, 3);
  p << 0, 0, 0, 2, 0, 0;
  q << 0, 1, 0;
  CHECK(chamfer(ad::constant(p), ad::constant(q)).item() == 7.0);
  CHECK(chamfer(ad::constant(p), ad::constant(q), ChamferReduction::Mean).item() == 4.0);
  // Float work precision stays close to the double reference.
  const float vf = chamfer(ad::constant(Tensor<float>(P.cast<float>())), ad::constant(Tensor<float>(Q.cast<float>()))).item();
  CHECK(vf == doctest::Approx(brute_chamfer(P, Q, ChamferReduction::Sum)).epsilon(1e-5));
}

TEST_CASE("chamfer of a set with itself is exactly zero") {
  const auto P = random_points<float>(3000, 13);
  CHECK(chamfer(ad::constant(Tensor<float>(P)), ad::constant(Tensor<float>(P))).item() == 0.0f);
  CHECK(chamfer(ad::constant(Tensor<float>(P)), ad::constant(Tensor<float>(P)), ChamferReduction::Mean).item() == 0.0f);
}

TEST_CASE("chamfer passes gradcheck (first and second order) where nearest neighbours are unambiguous") {
  const auto P = random_points<double>(16, 21);
  const auto Q = random_points<double>(11, 22);
  // Precondition: every argmin wins by far more than a finite-difference step can change it.
  REQUIRE(brute_nn(P, Q).margin > 1e-3);
  REQUIRE(brute_nn(Q, P).margin > 1e-3);
  for (auto r : {ChamferReduction::Sum, ChamferReduction::Mean}) {
    auto f = [r](const std::vector<Var<double>>& x) { return chamfer(x[0], x[1], r); };
    const auto c1 = ad::gradcheck("chamfer", f, {P, Q});
    CHECK_MESSAGE(c1.pass, "max ratio " << c1.max_ratio);
    const auto c2 = ad::gradgradcheck("chamfer", f, {P, Q});
    CHECK_MESSAGE(c2.pass, "max ratio " << c2.max_ratio);
  }
}

TEST_CASE("chamfer gradient is 2 (p - q*) plus the scatter of the other direction, analytically") {
  const auto P = random_points<double>(40, 31);
  const auto Q = random_points<double>(25, 32);
  const Brute a = brute_nn(P, Q), b = brute_nn(Q, P);
  for (auto r : {ChamferReduction::Sum, ChamferReduction::Mean}) {
    const double w1 = r == ChamferReduction::Mean ? 1.0 / 40 : 1.0, w2 = r == ChamferReduction::Mean ? 1.0 / 25 : 1.0;
    Tensor<double> eP = Tensor<double>::Zero(40, 3), eQ = Tensor<double>::Zero(25, 3);
    for (Eigen::Index i = 0; i < 40; ++i) {
      const Eigen::Index j = a.nn[std::size_t(i)];
      eP.row(i) += 2 * w1 * (P.row(i) - Q.row(j));
      eQ.row(j) -= 2 * w1 * (P.row(i) - Q.row(j));
    }
    for (Eigen::Index j = 0; j < 25; ++j) {
      const Eigen::Index i = b.nn[std::size_t(j)];
      eQ.row(j) += 2 * w2 * (Q.row(j) - P.row(i));
      eP.row(i) -= 2 * w2 * (Q.row(j) - P.row(i));
    }
    auto p = ad::param(Tensor<double>(P)), q = ad::param(Tensor<double>(Q));
    const auto g = ad::grad(std::vector<Var<double>>{chamfer(p, q, r)}, {p, q});
    CHECK((g[0].value() - eP).cwiseAbs().maxCoeff() < 1e-14);
    CHECK((g[1].value() - eQ).cwiseAbs().maxCoeff() < 1e-14);
  }
  // A fixed target (Q constant): the P gradient alone, and Q gets none.
  auto p = ad::param(Tensor<double>(P));
  const auto q = ad::constant(Tensor<double>(Q));
  const Var<double> loss = chamfer(p, q);
  ad::backward(loss);
  REQUIRE(p.grad().defined());
  CHECK(!q.requires_grad());
}

TEST_CASE("chamfer with a prebuilt target tree equals the plain call, and a wrong tree is refused") {
  const auto P = random_points<float>(2000, 41);
  const auto Q = random_points<float>(1500, 42);
  const KdTree<float> qt(Q);
  auto p1 = ad::param(Tensor<float>(P)), p2 = ad::param(Tensor<float>(P));
  const auto q = ad::constant(Tensor<float>(Q));
  const auto l1 = chamfer(p1, q, ChamferReduction::Mean);
  const auto l2 = chamfer(p2, q, qt, ChamferReduction::Mean);
  CHECK(l1.item() == l2.item());
  const auto g1 = ad::grad(std::vector<Var<float>>{l1}, {p1});
  const auto g2 = ad::grad(std::vector<Var<float>>{l2}, {p2});
  CHECK(same_bytes(g1[0].value(), g2[0].value()));
  const KdTree<float> other(random_points<float>(1500, 43));
  CHECK_THROWS_AS(chamfer(p1, q, other), Error);
  CHECK_THROWS_AS(chamfer(p1, ad::constant(Tensor<float>(0, 3))), Error);
}

TEST_CASE("chamfer value, gradients and matches are bit-identical with 1 and 2 threads") {
  const auto P = random_points<float>(40000, 51);
  const auto Q = random_points<float>(30000, 52);
  struct Run {
    float v;
    Tensor<float> gp, gq;
    ChamferInfo<float> info;
  };
  auto run = [&](int threads) {
    ThreadScope scope(threads);
    Run r;
    auto p = ad::param(Tensor<float>(P)), q = ad::param(Tensor<float>(Q));
    const auto l = chamfer(p, q, ChamferReduction::Sum, &r.info);
    r.v = l.item();
    const auto g = ad::grad(std::vector<Var<float>>{l}, {p, q});
    r.gp = g[0].value();
    r.gq = g[1].value();
    return r;
  };
  const Run a = run(1), b = run(2);
  CHECK(std::memcmp(&a.v, &b.v, sizeof(float)) == 0);
  CHECK(same_bytes(a.gp, b.gp));
  CHECK(same_bytes(a.gq, b.gq));
  CHECK(a.info.p_to_q == b.info.p_to_q);
  CHECK(a.info.q_to_p == b.info.q_to_p);
  CHECK(a.info.d2_p == b.info.d2_p);
}

TEST_CASE("eikonal loss of gradients of norm 2 is 1, of norm 1 is 0") {
  Tensor<double> g(3, 3);
  g << 2, 0, 0, 0, -2, 0, 1.2, 1.6, 0;  // all |g| = 2
  CHECK(eikonal_loss(ad::constant(g)).item() == doctest::Approx(1.0).epsilon(1e-15));
  g.row(1) << 0, 0.6, 0.8;  // |g| = 1: (1 + 0 + 1) / 3
  CHECK(eikonal_loss(ad::constant(g)).item() == doctest::Approx(2.0 / 3).epsilon(1e-15));
}

TEST_CASE("eikonal loss at a zero gradient row is 1 with a zero, finite gradient") {
  Tensor<float> g(2, 3);
  g << 0, 0, 0, 3, 0, 0;  // (1 + 4) / 2
  auto v = ad::param(Tensor<float>(g));
  const auto l = eikonal_loss(v);
  CHECK(l.item() == doctest::Approx(2.5f));
  const auto gr = ad::grad(std::vector<Var<float>>{l}, {v});
  CHECK(gr[0].value().allFinite());
  CHECK(gr[0].value().row(0).isZero());
  CHECK(gr[0].value()(1, 0) == doctest::Approx(2.0f));  // d/dx (x - 1)^2 / 2 at x = 3
  // All rows zero: loss 1, gradient zero.
  auto z = ad::param(Tensor<float>(Tensor<float>::Zero(4, 3)));
  const auto lz = eikonal_loss(z);
  CHECK(lz.item() == 1.0f);
  CHECK(ad::grad(std::vector<Var<float>>{lz}, {z})[0].value().isZero());
  CHECK_THROWS_AS(eikonal_loss(ad::constant(Tensor<float>(0, 3))), Error);
}

TEST_CASE("eikonal loss passes gradcheck and gradgradcheck") {
  auto g = random_points<double>(20, 61);
  auto f = [](const std::vector<Var<double>>& x) { return eikonal_loss(x[0]); };
  const auto c1 = ad::gradcheck("eikonal", f, {g});
  CHECK_MESSAGE(c1.pass, "max ratio " << c1.max_ratio);
  const auto c2 = ad::gradgradcheck("eikonal", f, {g});
  CHECK_MESSAGE(c2.pass, "max ratio " << c2.max_ratio);
}

TEST_CASE("eikonal loss reaches the SDF parameters through fused_mlp's input gradient (gradcheck)") {
  ad::MlpSpec s;
  s.d_in = 3;
  s.multires = 2;
  s.dims = {16, 16, 1};
  s.skip = {};
  s.beta = 4.f;
  s.check();
  std::mt19937_64 rng(71);
  std::normal_distribution<double> nd(0, 1);
  std::vector<Tensor<double>> params;
  for (int l = 0; l < s.layers(); ++l) {
    Tensor<double> w(s.dims[std::size_t(l)], s.in_dim(l));
    for (Eigen::Index i = 0; i < w.size(); ++i) w.data()[i] = nd(rng) / std::sqrt(double(s.in_dim(l)));
    params.push_back(w);
  }
  for (int l = 0; l < s.layers(); ++l) {
    Tensor<double> b(1, s.dims[std::size_t(l)]);
    for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = 0.1 * nd(rng);
    params.push_back(b);
  }
  const Tensor<double> x = random_points<double>(24, 72);
  const int L = s.layers();
  auto f = [&](const std::vector<Var<double>>& in) {
    std::vector<Var<double>> W(in.begin(), in.begin() + L), b(in.begin() + L, in.end());
    const auto y = ad::fused_mlp(s, ad::constant(Tensor<double>(x)), W, b, true);
    return eikonal_loss(ad::slice_cols(y, s.d_out(), 3));
  };
  const auto c = ad::gradcheck("eikonal through fused_mlp", f, params);
  CHECK_MESSAGE(c.pass, "max ratio " << c.max_ratio);
  // Not vacuous: the loss does depend on the weights.
  auto ps = std::vector<Var<double>>{};
  for (const auto& t : params) ps.push_back(ad::param(Tensor<double>(t)));
  const auto gr = ad::grad(std::vector<Var<double>>{f(ps)}, ps);
  CHECK(gr[0].value().cwiseAbs().maxCoeff() > 1e-6);
}

}  // namespace test_chamfer
