#pragma once
// optim/train_only.hpp: train one network of a model and freeze the rest, for the length of a scope.
//
// TrainOnly only(model, NeusModel::kColor) sets requires_grad on the parameters whose name starts with
// the prefix and clears it on the others; when the scope ends, normally or by an exception, every
// parameter requires gradients again (the state a model starts in).
#include <string>

#include <mneu/field/model.hpp>

namespace mneu::optim {

class TrainOnly {
 public:
  TrainOnly(NeusModel& model, const std::string& prefix) : m_(model) {
    for (auto& p : m_.params().all()) p.node->requires_grad = p.name().rfind(prefix, 0) == 0;
  }
  ~TrainOnly() {
    for (auto& p : m_.params().all()) p.node->requires_grad = true;
  }
  TrainOnly(const TrainOnly&) = delete;
  TrainOnly& operator=(const TrainOnly&) = delete;

 private:
  NeusModel& m_;
};

}  // namespace mneu::optim
