#pragma once
// autodiff/trace.hpp: a record of what backward did, for debugging NaNs and exploding gradients.
//
// While a TraceScope is alive, every backward pass run on this thread (ad::grad, ad::backward, and the
// passes inside extract/extract.hpp's backprop_nodes) appends one entry per node that received an adjoint,
// in the order the pass visits them: the output first, each node after every node that uses it (the
// reverse of the recording order, i.e. a topological order of the adjoint flow), so a node's adjoint is
// complete when it is listed. Leaves (parameters, inputs) are listed too, with their parameter names.
// Each entry has the op, the output shape, and the Frobenius norms (in double) of the node's value and
// of its adjoint: the first entry with a non-finite adjoint is where a NaN or Inf entered the backward
// pass, and a sudden jump in adjoint norms shows where gradients explode.
// Tracing reads values only (it records nothing on the tape) and costs one norm per node.
#include <cstddef>
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>

namespace mneu::ad {

struct TraceEntry {
  int pass = 0;           // which backward call within the scope (0-based)
  std::size_t step = 0;   // position within the pass
  std::string op;         // op name ("leaf" for leaves)
  std::string name;       // parameter name of a leaf ("" otherwise)
  long rows = 0, cols = 0;
  double value_norm = 0, adjoint_norm = 0;  // NaN when an entry is NaN, Inf when one is infinite
  bool value_finite = true, adjoint_finite = true;
};

struct Trace {
  std::vector<TraceEntry> entries;
  int passes = 0;
  // Index of the first entry whose adjoint is not finite (-1: none).
  long first_nonfinite_adjoint() const;
  // Index of the first entry whose value is not finite (-1: none).
  long first_nonfinite_value() const;
  // One line per entry: pass, step, op, shape, |value|, |adjoint|, name; a header and a marker on the
  // first non-finite adjoint.
  std::string to_text() const;
};

// Turns tracing on for this thread while alive; nests (the innermost scope receives the entries).
class TraceScope {
 public:
  explicit TraceScope(Trace& t);
  ~TraceScope();
  TraceScope(const TraceScope&) = delete;
  TraceScope& operator=(const TraceScope&) = delete;

 private:
  Trace* prev_;
};

namespace detail {
Trace* active_trace();
// Called by backward for each node with an adjoint.
template <class S>
void trace_node(Trace& t, int pass, const Var<S>& v, const Var<S>& adjoint);
}  // namespace detail

}  // namespace mneu::ad
