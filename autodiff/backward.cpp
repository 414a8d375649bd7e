#include <mneu/autodiff/backward.hpp>

#include <unordered_map>
#include <unordered_set>

#include <mneu/autodiff/ops.hpp>
#include <mneu/autodiff/trace.hpp>
#include <mneu/core/error.hpp>

namespace mneu::ad {

namespace {
thread_local bool g_grad_enabled = true;
}

bool grad_enabled() { return g_grad_enabled; }
NoGrad::NoGrad() : prev_(g_grad_enabled) { g_grad_enabled = false; }
NoGrad::~NoGrad() { g_grad_enabled = prev_; }
EnableGrad::EnableGrad() : prev_(g_grad_enabled) { g_grad_enabled = true; }
EnableGrad::~EnableGrad() { g_grad_enabled = prev_; }

template <class S>
std::vector<Var<S>> topo_order(const std::vector<Var<S>>& outputs) {
  // Iterative DFS (graphs of deep networks would overflow a recursive one).
  std::vector<Var<S>> order;
  std::unordered_set<const Node<S>*> seen;
  std::vector<std::pair<Var<S>, std::size_t>> stack;
  for (const auto& o : outputs) {
    if (!o.requires_grad() || seen.count(o.node.get())) continue;
    seen.insert(o.node.get());
    stack.push_back({o, 0});
    while (!stack.empty()) {
      auto& [v, i] = stack.back();
      if (i < v.node->inputs.size()) {
        const Var<S> child = v.node->inputs[i++];
        if (child.requires_grad() && !seen.count(child.node.get())) {
          seen.insert(child.node.get());
          stack.push_back({child, 0});
        }
      } else {
        order.push_back(v);
        stack.pop_back();
      }
    }
  }
  return order;
}

namespace {

template <class S>
void accumulate(std::unordered_map<const Node<S>*, Var<S>>& adj, const Var<S>& x, const Var<S>& g) {
  if (g.rows() != x.rows() || g.cols() != x.cols())
    throw Error(std::string("backward: adjoint shape mismatch at op ") + x.op() + ": (" + std::to_string(g.rows()) +
                " x " + std::to_string(g.cols()) + ") for value (" + std::to_string(x.rows()) + " x " +
                std::to_string(x.cols()) + ")");
  auto it = adj.find(x.node.get());
  if (it == adj.end()) adj.emplace(x.node.get(), g);
  else it->second = add(it->second, g);
}

template <class S>
std::unordered_map<const Node<S>*, Var<S>> run_backward(const std::vector<Var<S>>& outputs,
                                                        const std::vector<Var<S>>& grad_outputs,
                                                        const std::unordered_set<const Node<S>*>& keep,
                                                        bool create_graph) {
  std::unordered_map<const Node<S>*, Var<S>> adj;
  for (std::size_t i = 0; i < outputs.size(); ++i) {
    if (!outputs[i].requires_grad()) continue;
    Var<S> seed = i < grad_outputs.size() && grad_outputs[i].defined()
                      ? grad_outputs[i]
                      : constant(Tensor<S>(Tensor<S>::Ones(outputs[i].rows(), outputs[i].cols())));
    accumulate(adj, outputs[i], seed);
  }
  const auto order = topo_order(outputs);
  Trace* trace = detail::active_trace();  // autodiff/trace.hpp: --trace
  const int pass = trace ? trace->passes++ : 0;
  auto run = [&]() {
    for (auto it = order.rbegin(); it != order.rend(); ++it) {
      const Var<S>& v = *it;
      auto a = adj.find(v.node.get());
      if (a == adj.end()) continue;
      if (trace) detail::trace_node(*trace, pass, v, a->second);
      if (!v.node->backward) continue;
      const Var<S> g = a->second;
      if (!keep.count(v.node.get())) adj.erase(a);  // intermediate adjoints are freed once used
      const auto gin = v.node->backward(g, v, v.node->inputs);
      for (std::size_t k = 0; k < v.node->inputs.size(); ++k)
        if (k < gin.size() && gin[k].defined() && v.node->inputs[k].requires_grad())
          accumulate(adj, v.node->inputs[k], gin[k]);
    }
  };
  if (create_graph) {
    EnableGrad on;
    run();
  } else {
    NoGrad off;
    run();
  }
  return adj;
}

}  // namespace

template <class S>
std::vector<Var<S>> grad(const std::vector<Var<S>>& outputs, const std::vector<Var<S>>& inputs,
                         const std::vector<Var<S>>& grad_outputs, bool create_graph) {
  std::unordered_set<const Node<S>*> keep;
  for (const auto& x : inputs) keep.insert(x.node.get());
  auto adj = run_backward(outputs, grad_outputs, keep, create_graph);
  std::vector<Var<S>> r;
  for (const auto& x : inputs) {
    auto it = adj.find(x.node.get());
    r.push_back(it != adj.end() ? it->second : constant(Tensor<S>(Tensor<S>::Zero(x.rows(), x.cols()))));
  }
  return r;
}

template <class S>
void backward(const Var<S>& output, const Var<S>& seed, bool create_graph) {
  if (!seed.defined() && output.value().size() != 1)
    throw Error("backward: output is not a scalar; pass a seed of its shape");
  // Keep adjoints of every leaf reachable from the output.
  std::unordered_set<const Node<S>*> keep;
  for (const auto& v : topo_order(std::vector<Var<S>>{output}))
    if (!v.node->backward) keep.insert(v.node.get());
  auto adj = run_backward(std::vector<Var<S>>{output}, std::vector<Var<S>>{seed}, keep, create_graph);
  for (auto& [node, g] : adj) {
    if (!keep.count(node)) continue;
    auto* n = const_cast<Node<S>*>(node);
    if (n->grad.defined()) {
      if (create_graph) {
        EnableGrad on;
        n->grad = add(n->grad, g);
      } else {
        NoGrad off;
        n->grad = add(n->grad, g);
      }
    } else {
      n->grad = g;
    }
  }
}

template std::vector<Var<float>> grad(const std::vector<Var<float>>&, const std::vector<Var<float>>&,
                                      const std::vector<Var<float>>&, bool);
template std::vector<Var<double>> grad(const std::vector<Var<double>>&, const std::vector<Var<double>>&,
                                       const std::vector<Var<double>>&, bool);
template void backward(const Var<float>&, const Var<float>&, bool);
template void backward(const Var<double>&, const Var<double>&, bool);
template std::vector<Var<float>> topo_order(const std::vector<Var<float>>&);
template std::vector<Var<double>> topo_order(const std::vector<Var<double>>&);

}  // namespace mneu::ad
