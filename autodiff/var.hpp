#pragma once
// autodiff/var.hpp: the tape's nodes and the handle Var that user code holds.
//
// A Var is one tensor (a whole batch: rows x features) and the op that made it. When gradients are
// recorded (GradMode on and some input requires grad) the node keeps its inputs and a backward function;
// otherwise it keeps only the value ("inference records nothing"). Backward functions are written with
// Var ops themselves, so running them with recording on (create_graph) records the backward pass and
// makes every gradient differentiable again: second order (grad of grad_x f) comes for free and exactly.
//
// Ownership is explicit: nodes are reference-counted by the Vars and nodes that point at them; the graph
// lives as long as its outputs are held. The recording switch is thread-local (like torch.no_grad) and is
// only flipped by the RAII guard NoGrad.
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/tensor.hpp"

namespace mneu::ad {

template <class S>
struct Node;

template <class S>
class Var {
 public:
  Var() = default;
  explicit Var(std::shared_ptr<Node<S>> n) : node(std::move(n)) {}

  bool defined() const { return node != nullptr; }
  const Tensor<S>& value() const { return node->value; }
  Tensor<S>& mutable_value() { return node->value; }  // for optimizers updating leaves in place
  Eigen::Index rows() const { return node->value.rows(); }
  Eigen::Index cols() const { return node->value.cols(); }
  bool requires_grad() const { return node && node->requires_grad; }
  const char* op() const;
  const std::string& name() const;
  // The gradient accumulated by backward() into this leaf (undefined until then).
  const Var& grad() const;
  void zero_grad();
  S item() const { return node->value(0, 0); }

  std::shared_ptr<Node<S>> node;
};

// The backward rule of an op: given the adjoint of its output, the output itself and its inputs,
// return one adjoint per input (an undefined Var where an input gets none).
template <class S>
using BackwardFn = std::function<std::vector<Var<S>>(const Var<S>& g, const Var<S>& out,
                                                     const std::vector<Var<S>>& in)>;

template <class S>
struct Node {
  Tensor<S> value;
  std::vector<Var<S>> inputs;
  BackwardFn<S> backward;
  const char* op = "leaf";
  bool requires_grad = false;
  std::string name;  // parameter name for leaves ("sdf.lin3.weight_v")
  Var<S> grad;
};

template <class S>
const char* Var<S>::op() const { return node->op; }
template <class S>
const std::string& Var<S>::name() const { return node->name; }
template <class S>
const Var<S>& Var<S>::grad() const { return node->grad; }
template <class S>
void Var<S>::zero_grad() { node->grad = Var<S>(); }

// Recording switch (thread-local). NoGrad turns recording off in its scope.
bool grad_enabled();
class NoGrad {
 public:
  NoGrad();
  ~NoGrad();
  NoGrad(const NoGrad&) = delete;
  NoGrad& operator=(const NoGrad&) = delete;

 private:
  bool prev_;
};
// Turns recording on in its scope (used by backward with create_graph).
class EnableGrad {
 public:
  EnableGrad();
  ~EnableGrad();
  EnableGrad(const EnableGrad&) = delete;
  EnableGrad& operator=(const EnableGrad&) = delete;

 private:
  bool prev_;
};

// Leaves.
template <class S>
Var<S> param(Tensor<S> value, std::string name = "") {
  auto n = std::make_shared<Node<S>>();
  n->value = std::move(value);
  n->requires_grad = true;
  n->name = std::move(name);
  return Var<S>(std::move(n));
}
template <class S>
Var<S> constant(Tensor<S> value) {
  auto n = std::make_shared<Node<S>>();
  n->value = std::move(value);
  return Var<S>(std::move(n));
}
template <class S>
Var<S> scalar(S v) {
  Tensor<S> t(1, 1);
  t(0, 0) = v;
  return constant(std::move(t));
}

// Makes an op node: records inputs and backward only when recording is on and an input needs grad.
template <class S>
Var<S> make_op(const char* op, Tensor<S> value, std::vector<Var<S>> inputs, BackwardFn<S> backward) {
  auto n = std::make_shared<Node<S>>();
  n->value = std::move(value);
  n->op = op;
  bool rg = false;
  if (grad_enabled())
    for (const auto& v : inputs) rg = rg || v.requires_grad();
  if (rg) {
    n->requires_grad = true;
    n->inputs = std::move(inputs);
    n->backward = std::move(backward);
  }
  return Var<S>(std::move(n));
}

}  // namespace mneu::ad
