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
#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <mneu/core/parallel.hpp>
#include <mneu/core/tensor.hpp>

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

// Checked numerics (mneu --check-numerics; autodiff/numerics.hpp): while a NumericsCheck is installed on
// the thread (NumericsScope; parallel_chunks carries it into the tasks the thread starts), every op's
// output and every adjoint a backward rule returns is tested for NaN/Inf, and the first bad one throws
// NumericsError naming the op, the shapes and finite ranges of its inputs and the parameters involved.
// Without one, the cost is one thread-local load per op.
class NumericsCheck;
namespace numerics_detail {
inline thread_local const char* t_backward_of = nullptr;  // the op whose backward rule is running
inline const NumericsCheck* installed() { return static_cast<const NumericsCheck*>(task_context().numerics); }
void count_checked(const NumericsCheck* c);  // numerics.cpp
}  // namespace numerics_detail
inline bool numerics_checked() { return numerics_detail::installed() != nullptr; }
// Throws NumericsError (numerics.cpp). adjoint_of < 0: `bad` is op's output; otherwise it is the adjoint
// that op's backward rule returned for input adjoint_of, and g is the output adjoint it was given.
template <class S>
[[noreturn]] void numerics_fail(const char* op, int adjoint_of, const Tensor<S>& bad, const std::vector<Var<S>>& in,
                                const Var<S>* g);

// Makes an op node: records inputs and backward only when recording is on and an input needs grad.
template <class S>
Var<S> make_op(const char* op, Tensor<S> value, std::vector<Var<S>> inputs, BackwardFn<S> backward) {
  if (const NumericsCheck* chk = numerics_detail::installed()) [[unlikely]] {
    numerics_detail::count_checked(chk);
    if (!value.allFinite()) numerics_fail<S>(op, -1, value, inputs, nullptr);
  }
  auto n = std::make_shared<Node<S>>();
  n->value = std::move(value);
  n->op = op;
  bool rg = false;
  if (grad_enabled())
    for (const auto& v : inputs) rg = rg || v.requires_grad();
  if (rg) {
    n->requires_grad = true;
    n->inputs = std::move(inputs);
    if (numerics_checked()) [[unlikely]] {
      // The rule's own ops are checked by make_op (and say whose backward they belong to); adjoints
      // made outside ops (fused_mlp's hand-written backward) are checked here.
      n->backward = [op, bw = std::move(backward)](const Var<S>& g, const Var<S>& out, const std::vector<Var<S>>& in) {
        const char* prev = numerics_detail::t_backward_of;
        numerics_detail::t_backward_of = op;
        struct Restore {
          const char* p;
          ~Restore() { numerics_detail::t_backward_of = p; }
        } restore{prev};
        std::vector<Var<S>> r = bw(g, out, in);
        const NumericsCheck* chk = numerics_detail::installed();  // the backward pass may run under another scope
        for (std::size_t k = 0; chk && k < r.size(); ++k) {
          if (!r[k].defined()) continue;
          numerics_detail::count_checked(chk);
          if (!r[k].value().allFinite()) numerics_fail<S>(op, int(k), r[k].value(), in, &g);
        }
        return r;
      };
    } else {
      n->backward = std::move(backward);
    }
  }
  return Var<S>(std::move(n));
}

}  // namespace mneu::ad
