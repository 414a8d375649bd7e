#pragma once
// optim/step_control.hpp: automatic step control for an optimisation whose loss must fall.
//
// Before each step the state (the parameters' values and Adam's moments) is remembered; once the step's
// loss is known, a state whose loss is within healthy_factor of the lowest loss so far becomes the state
// to go back to. A divergence is a loss that is not finite, or above blowup_factor x the lowest, or above
// back_factor x the lowest and no lower than the step before's for `patience` steps in a row, or above
// back_factor x the lowest for max_high steps in a row (a jump that comes back down, as Adam's first
// steps may make, is no divergence). step_back() then puts the parameters and Adam back at the last
// healthy state and multiplies the learning rate by lr_factor, and the caller does the steps since
// again. After max_backs step backs it throws Error instead.
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/optim/adam.hpp>

namespace mneu::optim {

struct StepControlOptions {
  float back_factor = 4.f;
  int patience = 2;
  float healthy_factor = 1.5f;
  double lr_factor = 0.3;
  int max_backs = 8;
  float blowup_factor = 100.f;
  int max_high = 10;
};

class StepControl {
 public:
  // params: what Adam updates (their values are copied at each step); adam: the optimiser, by reference.
  StepControl(std::vector<ad::Var<float>> params, Adam& adam, double lr, const StepControlOptions& opt);

  // Before the step numbered `step`: remember the state as it is.
  void begin(long step);
  // A fresh start of the reference (e.g. a new grid): the state as it is now is healthy, no loss seen yet.
  void restart(long step);
  // The step's loss: true when it diverges (the caller then calls step_back), false to go on.
  bool diverging(float loss);
  // Back to the last healthy state with a smaller learning rate; returns the step to do again. `why`
  // goes into the Error after max_backs.
  long step_back(const std::string& why);

  double lr() const { return lr_; }
  int backs() const { return backs_; }
  float lowest() const { return lowest_; }

 private:
  struct State {
    std::vector<Tensorf> values;
    Adam adam;
    long step = 0;
  };
  State capture(long step) const;

  std::vector<ad::Var<float>> params_;
  Adam& adam_;
  double lr_, lr0_;
  StepControlOptions opt_;
  std::vector<State> pending_, good_;  // at most one each (Adam has no default state)
  float lowest_ = 0, previous_ = 0;
  bool seen_ = false;
  int over_ = 0, high_ = 0, backs_ = 0;
};

}  // namespace mneu::optim
