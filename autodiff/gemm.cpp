#include <mneu/autodiff/gemm.hpp>

#include <vector>

#include <mneu/autodiff/kernel.hpp>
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
    // Rows of C are independent: split them; op(B) is packed once for all chunks (kernel.hpp).
    const PackedMatrix<S> Bp(B, tb);
    parallel_chunks(std::size_t(m), std::size_t(kRowChunk), [&](std::size_t b, std::size_t e, std::size_t) {
      const Eigen::Index r0 = Eigen::Index(b);
      kernel_gemm(C.data() + r0 * n, n, A.data() + r0 * k, k, Eigen::Index(e - b), Bp, static_cast<const S*>(nullptr),
                  false);
    });
    return;
  }
  if (tb) {  // A^T B^T = (B A)^T: not used by the tape's rules; Eigen's product
    C.noalias() = A.transpose() * B.transpose();
    return;
  }
  // C = A^T B: reduction over the rows of A, in fixed chunks whose partial products are added in order.
  const std::size_t nc = num_chunks(std::size_t(k), std::size_t(kRedChunk));
  std::vector<Tensor<S>> part(nc);
  parallel_chunks(std::size_t(k), std::size_t(kRedChunk), [&](std::size_t b, std::size_t e, std::size_t c) {
    Tensor<S>& P = nc == 1 ? C : part[c];
    P.resize(m, n);
    const Eigen::Index r0 = Eigen::Index(b);
    kernel_gemm_tn(P.data(), n, A.data() + r0 * m, m, B.data() + r0 * n, n, Eigen::Index(e - b), m, n, false);
  });
  if (nc == 1) return;
  C = part[0];
  for (std::size_t c = 1; c < nc; ++c) C += part[c];
}

template void gemm<float>(Tensor<float>&, const Tensor<float>&, bool, const Tensor<float>&, bool);
template void gemm<double>(Tensor<double>&, const Tensor<double>&, bool, const Tensor<double>&, bool);

}  // namespace mneu::ad
