#include "mesh/extract.hpp"

#include "autodiff/backward.hpp"
#include "autodiff/ops.hpp"
#include "core/error.hpp"

namespace mneu {

namespace {
constexpr std::int64_t kEvalChunk = 1 << 18;  // points per inference call (each call is itself parallel)
}

std::vector<float> evaluate_grid(const NeusModel& model, const RegularGrid& g) {
  validate_grid(g);
  const std::int64_t n = g.num_nodes();
  std::vector<float> values(static_cast<std::size_t>(n));
  Tensorf pts;
  for (std::int64_t b = 0; b < n; b += kEvalChunk) {
    const std::int64_t e = std::min(n, b + kEvalChunk);
    pts.resize(e - b, 3);
    grid_positions(g, b, e, pts.data());
    const SdfValues v = model.sdf_infer(pts, false, false);
    std::copy(v.sdf.data(), v.sdf.data() + (e - b), values.begin() + b);
  }
  return values;
}

std::vector<float> evaluate_nodes(const NeusModel& model, const Tensorf& nodes) {
  if (nodes.cols() != 3) throw Error("evaluate_nodes: nodes must be #nodes x 3");
  std::vector<float> values(static_cast<std::size_t>(nodes.rows()));
  for (Eigen::Index b = 0; b < nodes.rows(); b += kEvalChunk) {
    const Eigen::Index m = std::min<Eigen::Index>(kEvalChunk, nodes.rows() - b);
    const SdfValues v = model.sdf_infer(nodes.middleRows(b, m), false, false);
    std::copy(v.sdf.data(), v.sdf.data() + m, values.begin() + b);
  }
  return values;
}

void backprop_nodes(const NeusModel& model, const SparseNodeGrad& g,
                    const std::function<Eigen::Vector3f(std::int64_t)>& position, std::int64_t chunk) {
  using namespace ad;
  const std::int64_t n = std::int64_t(g.node.size());
  for (std::int64_t b = 0; b < n; b += chunk) {
    const std::int64_t m = std::min(chunk, n - b);
    Tensorf P(m, 3), G(m, 1);
    for (std::int64_t i = 0; i < m; ++i) {
      P.row(i) = position(g.node[std::size_t(b + i)]).transpose();
      G(i, 0) = g.grad[std::size_t(b + i)];
    }
    // sum_i grad_i * sdf(p_i): its gradient with respect to the parameters is the chain rule's last step.
    const SdfOutput so = model.sdf_forward(constant(P), false);
    backward(sum(mul(so.sdf, constant(G))));
  }
}

}  // namespace mneu
