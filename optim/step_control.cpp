#include <mneu/optim/step_control.hpp>

#include <cmath>
#include <cstdio>

#include <mneu/core/error.hpp>

namespace mneu::optim {

StepControl::StepControl(std::vector<ad::Var<float>> params, Adam& adam, double lr, const StepControlOptions& opt)
    : params_(std::move(params)), adam_(adam), lr_(lr), lr0_(lr), opt_(opt) {}

StepControl::State StepControl::capture(long step) const {
  State s{{}, adam_, step};
  s.values.reserve(params_.size());
  for (const auto& p : params_) s.values.push_back(p.value());
  return s;
}

void StepControl::begin(long step) {
  pending_.clear();
  pending_.push_back(capture(step));
}

void StepControl::restart(long step) {
  good_.clear();
  good_.push_back(capture(step));
  seen_ = false;
  over_ = high_ = 0;
}

bool StepControl::diverging(float loss) {
  if (!std::isfinite(loss)) return true;
  if (!seen_ || loss < lowest_) lowest_ = loss;
  const bool high = loss > opt_.back_factor * lowest_, rising = seen_ && loss >= previous_;
  seen_ = true;
  previous_ = loss;
  high_ = high ? high_ + 1 : 0;
  over_ = high && rising ? over_ + 1 : 0;
  if (loss > opt_.blowup_factor * lowest_ || over_ >= opt_.patience || high_ >= opt_.max_high) return true;
  if (loss <= opt_.healthy_factor * lowest_ && !pending_.empty()) good_.swap(pending_);
  return false;
}

long StepControl::step_back(const std::string& why) {
  if (good_.empty()) throw Error("step control: no state to go back to (" + why + ")");
  if (backs_ >= opt_.max_backs) {
    char m[160];
    std::snprintf(m, sizeof m, " after %d step backs (learning rate %.3g, from %.3g)", backs_, lr_, lr0_);
    throw Error(why + m + "; nothing is written");
  }
  ++backs_;
  const State& g = good_.front();
  for (std::size_t k = 0; k < params_.size(); ++k) params_[k].mutable_value() = g.values[k];
  adam_ = g.adam;
  lr_ *= opt_.lr_factor;
  const double f = lr_ / lr0_;
  adam_.set_schedule([f](long) { return f; });
  over_ = high_ = 0;
  seen_ = false;  // the losses since were undone (and may have come from stale values): a new reference
  pending_.clear();
  return g.step;
}

}  // namespace mneu::optim
