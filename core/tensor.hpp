#pragma once
// core/tensor.hpp: the tensor of mneu is a 2-D row-major Eigen matrix, rows = batch, cols = features.
// Scalar is float for work and double for gradient checks.
#include <Eigen/Core>

namespace mneu {

template <class S>
using Tensor = Eigen::Matrix<S, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <class S>
using RowVec = Eigen::Matrix<S, 1, Eigen::Dynamic, Eigen::RowMajor>;

using Tensorf = Tensor<float>;
using Tensord = Tensor<double>;

}  // namespace mneu
