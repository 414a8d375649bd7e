// The micro-kernel (autodiff/kernel.hpp) against a plain triple loop in long double, on every edge shape
// of its register blocks, and the properties the network relies on.
#include <doctest/doctest.h>

#include <cstring>
#include <random>

#include <mneu/autodiff/gemm.hpp>
#include <mneu/autodiff/kernel.hpp>

namespace test_kernel {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using namespace mneu::ad;
using Eigen::Index;

namespace {

template <class S>
Tensor<S> random(Index r, Index c, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  Tensor<S> t(r, c);
  for (Index i = 0; i < t.size(); ++i) t.data()[i] = S(u(rng));
  return t;
}

// Largest |got - want| / (sum_k |a||b| + |bias|): the rounding bound of a dot product, whatever its order.
template <class S>
double rel_err(const Tensor<S>& got, const Tensor<S>& A, bool ta, const Tensor<S>& B, bool tb, const Tensor<S>* bias = nullptr) {
  const Index m = got.rows(), n = got.cols(), k = ta ? A.rows() : A.cols();
  double worst = 0;
  for (Index i = 0; i < m; ++i)
    for (Index j = 0; j < n; ++j) {
      long double s = bias ? (*bias)(0, j) : 0, mag = bias ? std::abs((long double)(*bias)(0, j)) : 0;
      for (Index q = 0; q < k; ++q) {
        const long double a = ta ? A(q, i) : A(i, q), b = tb ? B(j, q) : B(q, j);
        s += a * b;
        mag += std::abs(a * b);
      }
      worst = std::max(worst, double(std::abs((long double)got(i, j) - s) / (mag + 1e-30L)));
    }
  return worst;
}

}  // namespace

TEST_CASE_TEMPLATE("the kernel's products equal the plain sums on every edge of its blocks", S, float, double) {
  const double tol = sizeof(S) == 4 ? 4e-6 : 1e-14;
  // Row counts around the register block (up to 8 rows), columns around the vector and panel widths
  // (up to 64), reductions from empty to past the reduction block (320).
  for (Index m : {1, 5, 6, 8, 9, 17})
    for (Index n : {1, 7, 16, 17, 47, 48, 49, 64, 65, 100})
      for (Index k : {0, 1, 3, 39, 400}) {
        CAPTURE(m);
        CAPTURE(n);
        CAPTURE(k);
        const unsigned seed = unsigned(m * 1000 + n * 10 + k);
        const Tensor<S> A = random<S>(m, k, seed), Wt = random<S>(n, k, seed + 1), W = random<S>(k, n, seed + 2);
        const Tensor<S> bias = random<S>(1, n, seed + 3);
        Tensor<S> C;
        matmul_packed<S>(C, A, PackedMatrix<S>(Wt, true), bias.data());  // A W^T + b
        REQUIRE(C.rows() == m);
        REQUIRE(C.cols() == n);
        CHECK(rel_err(C, A, false, Wt, true, &bias) < tol);
        matmul_packed<S>(C, A, PackedMatrix<S>(W, false));  // A W
        CHECK(rel_err(C, A, false, W, false) < tol);
        // A^T B, then accumulated onto a start value.
        const Tensor<S> At = random<S>(k, m, seed + 4), B = random<S>(k, n, seed + 5);
        Tensor<S> D(m, n);
        matmul_tn<S>(D, At, B, false);
        CHECK(rel_err(D, At, true, B, false) < tol);
        const Tensor<S> D0 = D;
        matmul_tn<S>(D, At, B, true);
        Tensor<S> twice = 2 * D0;
        CHECK((D - twice).cwiseAbs().maxCoeff() <= 4 * tol * (1 + twice.cwiseAbs().maxCoeff()) * double(k + 1));
      }
}

TEST_CASE("the kernel reads and writes only the block it is given") {
  // A block of rows inside a wider matrix, written into a block of a wider C: the cells around it keep
  // their sentinel, and the block equals the product computed on its own.
  const Tensorf big = random<float>(20, 50, 7), W = random<float>(33, 40, 8);
  const PackedMatrix<float> Wp(W, true);
  Tensorf C = Tensorf::Constant(12, 60, 12345.f);
  kernel_gemm<float>(C.data() + 1 * 60 + 5, 60, big.data() + 3 * 50 + 2, 50, 9, Wp, nullptr, false);
  Tensorf alone;
  matmul_packed<float>(alone, big.block(3, 2, 9, 40), Wp);
  for (Index i = 0; i < 12; ++i)
    for (Index j = 0; j < 60; ++j) {
      const bool inside = i >= 1 && i < 10 && j >= 5 && j < 38;
      if (inside)
        CHECK(C(i, j) == alone(i - 1, j - 5));
      else
        CHECK(C(i, j) == 12345.f);
    }
}

TEST_CASE("a row's product does not depend on the rows computed with it") {
  // The chunks of a batch may end anywhere in the register blocks: each row must come out the same.
  const Tensorf A = random<float>(37, 256, 11), W = random<float>(257, 256, 12);
  const PackedMatrix<float> Wp(W, true);
  Tensorf all, part;
  matmul_packed<float>(all, A, Wp);
  for (Index r0 : {0, 3, 8, 29}) {
    matmul_packed<float>(part, A.middleRows(r0, 37 - r0), Wp);
    CHECK(std::memcmp(part.data(), all.data() + r0 * 257, sizeof(float) * std::size_t(part.size())) == 0);
  }
}

TEST_CASE("gemm: every transpose form equals the kernel's plain sums, one chunk or many") {
  for (Index rows : {5, 300, 4100}) {  // past the row chunk (256) and the reduction chunk (2048)
    CAPTURE(rows);
    const Tensord X = random<double>(rows, 19, 21), Y = random<double>(rows, 23, 22), V = random<double>(23, 19, 23);
    Tensord C;
    gemm(C, X, false, V, true);  // X V^T
    CHECK(rel_err(C, X, false, V, true) < 1e-14);
    const Tensord Vt = V.transpose();
    gemm(C, X, false, Vt, false);  // X V^T again, from the transposed copy
    CHECK(rel_err(C, X, false, Vt, false) < 1e-14);
    gemm(C, X, true, Y, false);  // X^T Y: the reduction over rows
    CHECK(rel_err(C, X, true, Y, false) < 1e-14);
    const Tensord Yt = Y.transpose();
    gemm(C, X, true, Yt, true);
    CHECK(rel_err(C, X, true, Yt, true) < 1e-14);
  }
}

}  // namespace test_kernel
