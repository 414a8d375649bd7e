#include <mneu/autodiff/trace.hpp>

#include <cmath>
#include <cstdio>

namespace mneu::ad {

namespace {
thread_local Trace* t_trace = nullptr;

template <class S>
double frob(const Tensor<S>& t, bool& finite) {
  double s = 0;
  finite = true;
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    const double x = double(t.data()[i]);
    if (!std::isfinite(x)) finite = false;
    s += x * x;
  }
  if (!finite) {
    for (Eigen::Index i = 0; i < t.size(); ++i)
      if (std::isnan(double(t.data()[i]))) return NAN;
    return INFINITY;
  }
  return std::sqrt(s);
}
}  // namespace

TraceScope::TraceScope(Trace& t) : prev_(t_trace) { t_trace = &t; }
TraceScope::~TraceScope() { t_trace = prev_; }

namespace detail {
Trace* active_trace() { return t_trace; }

template <class S>
void trace_node(Trace& t, int pass, const Var<S>& v, const Var<S>& adjoint) {
  TraceEntry e;
  e.pass = pass;
  e.step = 0;
  for (auto it = t.entries.rbegin(); it != t.entries.rend(); ++it)
    if (it->pass == pass) {
      e.step = it->step + 1;
      break;
    }
  e.op = v.node->op ? v.node->op : "?";
  e.name = v.node->name;
  e.rows = long(v.rows());
  e.cols = long(v.cols());
  e.value_norm = frob(v.value(), e.value_finite);
  e.adjoint_norm = frob(adjoint.value(), e.adjoint_finite);
  t.entries.push_back(std::move(e));
}
template void trace_node(Trace&, int, const Var<float>&, const Var<float>&);
template void trace_node(Trace&, int, const Var<double>&, const Var<double>&);
}  // namespace detail

long Trace::first_nonfinite_adjoint() const {
  for (std::size_t i = 0; i < entries.size(); ++i)
    if (!entries[i].adjoint_finite) return long(i);
  return -1;
}
long Trace::first_nonfinite_value() const {
  for (std::size_t i = 0; i < entries.size(); ++i)
    if (!entries[i].value_finite) return long(i);
  return -1;
}

std::string Trace::to_text() const {
  std::string s =
      "# mneu tape trace: one line per node that received an adjoint, in the order backward visits them\n"
      "# (output first; a node's adjoint is complete when listed). Norms are Frobenius norms.\n"
      "# pass step op shape |value| |adjoint| [parameter]\n";
  const long bad = first_nonfinite_adjoint();
  char buf[512];
  for (std::size_t i = 0; i < entries.size(); ++i) {
    const TraceEntry& e = entries[i];
    std::snprintf(buf, sizeof buf, "%d %zu %s %ldx%ld %.6e %.6e%s%s%s\n", e.pass, e.step, e.op.c_str(), e.rows, e.cols,
                  e.value_norm, e.adjoint_norm, e.name.empty() ? "" : " ", e.name.c_str(),
                  long(i) == bad ? "  <-- first non-finite adjoint" : "");
    s += buf;
  }
  return s;
}

}  // namespace mneu::ad
