#pragma once
// mesh/chamfer.hpp: the losses of geometry editing (paper Sec. 3.4) as tape ops: the Chamfer distance
// D_cd(S1, S2) (eq. chamfer) and the Eikonal term L_reg (Gropp et al.).
//
// Chamfer, eq. (chamfer):  D_cd = w1 sum_{x in S1} min_{y in S2} |x - y|^2 + w2 sum_{y in S2} min_{x in S1} |x - y|^2
// with w = 1 (ChamferReduction::Sum, the paper) or w1 = 1/|S1|, w2 = 1/|S2| (Mean, as pytorch3d's
// chamfer_distance with point_reduction="mean"). Nearest neighbours come from k-d trees (mesh/kdtree.hpp),
// queried in parallel over fixed chunks; the value is summed in double per chunk, chunks added in order,
// so it is bit-identical for any thread count.
//
// Gradient: the argmin is piecewise constant, so with y*(x) the nearest neighbour held fixed,
//   dD/dx = 2 w1 (x - y*(x)) + sum_{y : x*(y) = x} 2 w2 (x - y)
// (the second term scatters the other direction's residuals onto the points they chose), and likewise
// for S2. The backward rule is written with tape ops (gather_rows, sub, mul, scale, scatter_add_rows), so it
// is itself recorded under create_graph: second order exists (Hessian 2 w I on matched pairs, argmins held
// fixed), though editing only needs first order. Ties in the argmin are broken by the tree's order.
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/mesh/kdtree.hpp>

namespace mneu {

enum class ChamferReduction { Sum, Mean };

// What the forward pass found, for metrics and debugging (squared distances in the units of the points).
template <class S>
struct ChamferInfo {
  std::vector<Eigen::Index> p_to_q;  // #P: index into Q of each point of P's nearest neighbour
  std::vector<S> d2_p;               // #P: its squared distance
  std::vector<Eigen::Index> q_to_p;  // #Q: index into P of each point of Q's nearest neighbour
  std::vector<S> d2_q;               // #Q
  double sum_p = 0, sum_q = 0;       // sum of d2_p, of d2_q (accumulated in double)
};

// P #P x 3, Q #Q x 3 (both non-empty, finite). Returns the 1 x 1 loss; gradients flow to whichever of P
// and Q requires them. Builds one k-d tree on each set per call.
template <class S>
ad::Var<S> chamfer(const ad::Var<S>& P, const ad::Var<S>& Q, ChamferReduction r = ChamferReduction::Sum,
                   ChamferInfo<S>* info = nullptr);
// The same with a tree built once on Q's value (a fixed target: the samples of the edited mesh); only P's
// tree is built per call. q_tree.points() must equal Q.value() (checked; Error otherwise).
template <class S>
ad::Var<S> chamfer(const ad::Var<S>& P, const ad::Var<S>& Q, const KdTree<S>& q_tree,
                   ChamferReduction r = ChamferReduction::Sum, ChamferInfo<S>* info = nullptr);

// Eikonal term: mean over rows of (|g_i| - 1)^2, g = grad_x f (#N x D, usually D = 3, N > 0), 1 x 1.
// (The paper's L_reg sums over S1: multiply by N for that.) Built from recorded tape ops, so it is
// differentiable at any order; with g from fused_mlp(..., with_input_grad) the gradient reaches the SDF
// parameters through the fused op's exact second-order backward.
// Rows with |g|^2 == 0 (as computed in S) contribute exactly 1 and no gradient: |g| has no derivative
// there and we take the zero subgradient (as PyTorch's norm backward does), so no 0/0 NaN appears.
template <class S>
ad::Var<S> eikonal_loss(const ad::Var<S>& grad);

}  // namespace mneu
