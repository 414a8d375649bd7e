#pragma once
// autodiff/params.hpp: named parameters in a module tree ("sdf.lin3.weight_v"), so that gradients can
// be printed, saved and frozen by name or prefix. The store owns the leaves; networks keep Vars that
// point at the same nodes.
#include <map>
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/error.hpp>

namespace mneu::ad {

template <class S>
class ParamStore {
 public:
  // Registers a new leaf under a unique name and returns it.
  Var<S> add(const std::string& name, Tensor<S> value) {
    if (index_.count(name)) throw Error("parameter '" + name + "' registered twice");
    Var<S> v = param(std::move(value), name);
    index_[name] = order_.size();
    order_.push_back(v);
    return v;
  }
  bool contains(const std::string& name) const { return index_.count(name) > 0; }
  const Var<S>& at(const std::string& name) const {
    auto it = index_.find(name);
    if (it == index_.end()) throw Error("no parameter named '" + name + "'");
    return order_[it->second];
  }
  // In registration order (stable: optimizer state and files follow it).
  const std::vector<Var<S>>& all() const { return order_; }
  std::vector<Var<S>> with_prefix(const std::string& prefix) const {
    std::vector<Var<S>> r;
    for (const auto& v : order_)
      if (v.name().compare(0, prefix.size(), prefix) == 0) r.push_back(v);
    return r;
  }
  // Frozen parameters do not require grad: the tape records nothing for them.
  void set_trainable(const std::string& prefix, bool trainable) {
    for (auto& v : order_)
      if (v.name().compare(0, prefix.size(), prefix) == 0) v.node->requires_grad = trainable;
  }
  void zero_grad() {
    for (auto& v : order_) v.zero_grad();
  }
  std::size_t count() const {
    std::size_t n = 0;
    for (const auto& v : order_) n += std::size_t(v.value().size());
    return n;
  }

 private:
  std::vector<Var<S>> order_;
  std::map<std::string, std::size_t> index_;
};

}  // namespace mneu::ad
