// autodiff/numerics.cpp: the reports of the checked-numerics mode (numerics.hpp).
#include <mneu/autodiff/numerics.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <unordered_set>

namespace mneu::ad {

void numerics_detail::count_checked(const NumericsCheck* c) { c->checked_.fetch_add(1, std::memory_order_relaxed); }

NumericsScope::NumericsScope(const NumericsCheck* check) : prev_(task_context().numerics) {
  task_context().numerics = check;
}
NumericsScope::~NumericsScope() { task_context().numerics = prev_; }

namespace {
template <class S>
std::string shape_of(const Tensor<S>& t) {
  char b[64];
  std::snprintf(b, sizeof b, "(%ld x %ld)", long(t.rows()), long(t.cols()));
  return b;
}
std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}
}  // namespace

template <class S>
std::string describe_tensor(const Tensor<S>& t) {
  long nan = 0, inf = 0, fin = 0;
  double lo = std::numeric_limits<double>::infinity(), hi = -lo;
  const S* d = t.data();
  for (Eigen::Index i = 0; i < t.size(); ++i) {
    const double v = double(d[i]);
    if (std::isnan(v)) ++nan;
    else if (std::isinf(v)) ++inf;
    else {
      ++fin;
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  }
  std::string s = shape_of(t);
  if (fin > 0) s += " min " + num(lo) + " max " + num(hi);
  else if (t.size() > 0) s += " no finite value";
  else s += " empty";
  return s + ", " + std::to_string(nan) + " NaN, " + std::to_string(inf) + " Inf";
}

template <class S>
std::vector<std::string> parameters_involved(const std::vector<Var<S>>& vars) {
  std::set<std::string> names;
  std::unordered_set<const Node<S>*> seen;
  std::vector<const Node<S>*> stack;
  for (const auto& v : vars)
    if (v.defined() && seen.insert(v.node.get()).second) stack.push_back(v.node.get());
  // Bounded walk: a report must not cost more than the graph it describes.
  std::size_t visited = 0;
  while (!stack.empty() && visited < 1000000) {
    const Node<S>* n = stack.back();
    stack.pop_back();
    ++visited;
    if (!n->name.empty()) names.insert(n->name);
    for (const auto& in : n->inputs)
      if (in.defined() && seen.insert(in.node.get()).second) stack.push_back(in.node.get());
  }
  return {names.begin(), names.end()};
}

template <class S>
void numerics_fail(const char* op, int adjoint_of, const Tensor<S>& bad, const std::vector<Var<S>>& in, const Var<S>* g) {
  const char* bwd = numerics_detail::t_backward_of;
  std::string d;
  if (adjoint_of < 0) {
    d = "output " + describe_tensor(bad);
    if (bwd) d += " (in the backward of '" + std::string(bwd) + "')";
  } else {
    d = "backward produced a non-finite adjoint for input " + std::to_string(adjoint_of) + ": " + describe_tensor(bad);
    if (g) d += "; output adjoint " + describe_tensor(g->value());
  }
  for (std::size_t k = 0; k < in.size(); ++k) {
    d += "; input " + std::to_string(k);
    if (in[k].defined()) {
      if (!in[k].name().empty()) d.append(" '").append(in[k].name()).append("'");
      else d.append(" [").append(in[k].op()).append("]");
      d.append(" ").append(describe_tensor(in[k].value()));
    } else {
      d += " undefined";
    }
  }
  const auto params = parameters_involved(in);
  if (params.empty()) {
    d += "; no parameters involved";
  } else {
    d += "; parameters involved:";
    const std::size_t shown = std::min<std::size_t>(params.size(), 24);
    for (std::size_t i = 0; i < shown; ++i) d += (i ? ", " : " ") + params[i];
    if (shown < params.size()) d += " and " + std::to_string(params.size() - shown) + " more";
  }
  throw NumericsError(op, adjoint_of < 0 ? std::string(bwd ? bwd : "") : std::string(op), params, d);
}

template std::string describe_tensor(const Tensor<float>&);
template std::string describe_tensor(const Tensor<double>&);
template std::vector<std::string> parameters_involved(const std::vector<Var<float>>&);
template std::vector<std::string> parameters_involved(const std::vector<Var<double>>&);
template void numerics_fail(const char*, int, const Tensor<float>&, const std::vector<Var<float>>&, const Var<float>*);
template void numerics_fail(const char*, int, const Tensor<double>&, const std::vector<Var<double>>&, const Var<double>*);

}  // namespace mneu::ad
