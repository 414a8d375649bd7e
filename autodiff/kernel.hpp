#pragma once
// autodiff/kernel.hpp: the single-threaded matrix kernel under the network's products.
//
// The network's layers multiply a chunk of rows (256 points) by a weight matrix of at most a few hundred
// columns: C = A W^T (a layer), C = A W (the gradient with respect to its input) and C += A^T B (the
// gradient with respect to its weights). A general BLAS spends much of such small products on copying
// both operands into its blocked layout; here the weight operand is packed once per pass (PackedMatrix:
// column panels, K x NR each, contiguous and zero-padded) and reused by every chunk, the activation
// operand is read in place, and a register-blocked micro-kernel (MR rows x NR columns of C held in
// vector registers through each reduction block of up to 320) does the products with fused multiply-adds. The vector width
// is the build's: AVX-512 (16 floats), AVX2 with FMA (8) or a portable 16-byte vector (SSE2 on x86-64
// without -march=native, NEON elsewhere); double uses the same code at half the width.
//
// Each product is single-threaded: the callers run it inside their own fixed chunks (core/parallel.hpp),
// and its summation order (k ascending for each element, from the bias or the existing C) depends only on
// the shapes, so results never depend on the thread count.
#include <memory>

#include <mneu/core/tensor.hpp>

namespace mneu::ad {

// A K x N matrix B in the micro-kernel's layout: column panels of NR columns (the last one narrower,
// rounded up to the vector width), each K x width, row after row, zero-padded.
template <class S>
class PackedMatrix {
 public:
  PackedMatrix() = default;
  // B = W^T (transpose: W is N x K) or B = W (W is K x N).
  PackedMatrix(const Tensor<S>& W, bool transpose) { pack(W.data(), W.rows(), W.cols(), W.cols(), transpose); }
  // The same from a row-major block (ld: elements between rows).
  void pack(const S* w, Eigen::Index rows, Eigen::Index cols, Eigen::Index ld, bool transpose);
  Eigen::Index k() const { return k_; }
  Eigen::Index n() const { return n_; }
  const S* data() const { return data_; }
  bool empty() const { return n_ == 0; }

 private:
  std::unique_ptr<S[]> buf_;
  S* data_ = nullptr;  // 64-byte aligned
  Eigen::Index k_ = 0, n_ = 0;
};

// C (m x n) = A B (+ bias, a row of n values; or + C itself with accumulate). A: m x k row-major with
// row stride lda; C: row stride ldc.
template <class S>
void kernel_gemm(S* C, Eigen::Index ldc, const S* A, Eigen::Index lda, Eigen::Index m, const PackedMatrix<S>& B,
                 const S* bias, bool accumulate);

// C (m x n) = A^T B (accumulate: C += A^T B), A: k x m, B: k x n, both row-major (the reduction runs over
// their rows). B is packed on the way.
template <class S>
void kernel_gemm_tn(S* C, Eigen::Index ldc, const S* A, Eigen::Index lda, const S* B, Eigen::Index ldb, Eigen::Index k,
                    Eigen::Index m, Eigen::Index n, bool accumulate);

// Eigen-shaped forms of the two, for whole tensors or blocks of rows.
// C = A B (+ bias row), C resized to A.rows() x B.n().
template <class S>
void matmul_packed(Tensor<S>& C, const Eigen::Ref<const Tensor<S>>& A, const PackedMatrix<S>& B, const S* bias = nullptr);
// C (+)= A^T B; C must have the right shape when accumulate.
template <class S>
void matmul_tn(Eigen::Ref<Tensor<S>> C, const Eigen::Ref<const Tensor<S>>& A, const Eigen::Ref<const Tensor<S>>& B,
               bool accumulate);

// The instruction set the kernel was built for ("avx512", "avx2", "generic") and its vector width in floats.
const char* kernel_isa();
int kernel_float_lanes();

}  // namespace mneu::ad
