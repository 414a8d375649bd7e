#pragma once
// autodiff/gemm.hpp: C = op(A) op(B) on row-major tensors, parallel over fixed row chunks of C.
// The products run on the micro-kernel of kernel.hpp, op(B) packed once per call. A product whose
// reduction runs over rows (A^T B) is split over fixed chunks of those rows and the partial products are
// added in chunk order, so the result never depends on the thread count.
#include <mneu/core/tensor.hpp>

namespace mneu::ad {

template <class S>
void gemm(Tensor<S>& C, const Tensor<S>& A, bool ta, const Tensor<S>& B, bool tb);

}  // namespace mneu::ad
