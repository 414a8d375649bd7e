#pragma once
// autodiff/backward.hpp: reverse mode over the recorded graph.
//
// The graph is recorded as ops run; backward linearises it (depth-first post-order from the outputs,
// which is the recording order restricted to what the outputs depend on) and walks it in reverse,
// accumulating adjoints. With create_graph the backward rules run with recording on, so the returned
// gradients are themselves differentiable (second order).
// While an autodiff/trace.hpp TraceScope is alive on the calling thread, each pass records every node it
// gives an adjoint (op, shape, value and adjoint norms) in the order it visits them.
#include <vector>

#include <mneu/autodiff/var.hpp>

namespace mneu::ad {

// Gradients of sum_i <grad_outputs[i], outputs[i]> with respect to `inputs` (torch.autograd.grad).
// An undefined grad_output means ones. An input the outputs do not depend on gets a zero tensor.
template <class S>
std::vector<Var<S>> grad(const std::vector<Var<S>>& outputs, const std::vector<Var<S>>& inputs,
                         const std::vector<Var<S>>& grad_outputs = {}, bool create_graph = false);

// Accumulates d(output)/d(leaf) into every leaf's grad() (output must be 1 x 1 unless a seed is given).
template <class S>
void backward(const Var<S>& output, const Var<S>& seed = Var<S>(), bool create_graph = false);

// The ops of the graph below `output` in execution order (for traces and tests).
template <class S>
std::vector<Var<S>> topo_order(const std::vector<Var<S>>& outputs);

}  // namespace mneu::ad
