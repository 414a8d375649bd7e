#include <mneu/autodiff/gemm.hpp>

#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu::ad {

namespace {
constexpr Eigen::Index kRowChunk = 256;   // rows of C per task
constexpr Eigen::Index kRedChunk = 2048;  // rows of the reduction per partial product
}  // namespace

template <class S>
void gemm(Tensor<S>& C, const Tensor<S>& A, bool ta, const Tensor<S>& B, bool tb) {
  const Eigen::Index m = ta ? A.cols() : A.rows();
  const Eigen::Index k = ta ? A.rows() : A.cols();
  const Eigen::Index kb = tb ? B.cols() : B.rows();
  const Eigen::Index n = tb ? B.rows() : B.cols();
  if (k != kb)
    throw Error("matmul: inner dimensions differ (" + std::to_string(k) + " vs " + std::to_string(kb) + ")");
  C.resize(m, n);
  if (m == 0 || n == 0) return;
  if (k == 0) {
    C.setZero();
    return;
  }
  if (!ta) {
    // Rows of C are independent: split them.
    parallel_chunks(std::size_t(m), std::size_t(kRowChunk), [&](std::size_t b, std::size_t e, std::size_t) {
      const Eigen::Index r0 = Eigen::Index(b), nr = Eigen::Index(e - b);
      if (tb)
        C.middleRows(r0, nr).noalias() = A.middleRows(r0, nr) * B.transpose();
      else
        C.middleRows(r0, nr).noalias() = A.middleRows(r0, nr) * B;
    });
    return;
  }
  // C = A^T op(B): reduction over the rows of A.
  const std::size_t nc = num_chunks(std::size_t(k), std::size_t(kRedChunk));
  if (nc == 1) {
    if (tb)
      C.noalias() = A.transpose() * B.transpose();
    else
      C.noalias() = A.transpose() * B;
    return;
  }
  std::vector<Tensor<S>> part(nc);
  parallel_chunks(std::size_t(k), std::size_t(kRedChunk), [&](std::size_t b, std::size_t e, std::size_t c) {
    const Eigen::Index r0 = Eigen::Index(b), nr = Eigen::Index(e - b);
    if (tb)
      part[c].noalias() = A.middleRows(r0, nr).transpose() * B.middleCols(r0, nr).transpose();
    else
      part[c].noalias() = A.middleRows(r0, nr).transpose() * B.middleRows(r0, nr);
  });
  C = part[0];
  for (std::size_t c = 1; c < nc; ++c) C += part[c];
}

template void gemm<float>(Tensor<float>&, const Tensor<float>&, bool, const Tensor<float>&, bool);
template void gemm<double>(Tensor<double>&, const Tensor<double>&, bool, const Tensor<double>&, bool);

}  // namespace mneu::ad
