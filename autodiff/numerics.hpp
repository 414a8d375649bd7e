#pragma once
// autodiff/numerics.hpp: the checked-numerics mode of the tape (mneu --check-numerics).
//
// When on, make_op (var.hpp) tests every op's output, and every adjoint a backward rule returns, for
// NaN and Inf; the first bad tensor throws NumericsError. Its message names the op (and, inside
// backward, the op whose rule was running), the output's shape and NaN/Inf counts, each input's shape
// and finite range (min, max, NaN and Inf counts) and the named parameters the inputs depend on.
// Off (the default), the only cost is one relaxed atomic load per op.
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/error.hpp>

namespace mneu::ad {

struct NumericsError : Error {
  std::string op;                       // the op whose output (or adjoint) is not finite
  std::string backward_of;              // non-empty inside a backward rule: that rule's op
  std::vector<std::string> parameters;  // named leaves the op's inputs depend on (sorted)
  NumericsError(std::string op_, std::string backward_of_, std::vector<std::string> params, std::string detail)
      : Error("", "op '" + op_ + "'", std::move(detail)), op(std::move(op_)), backward_of(std::move(backward_of_)),
        parameters(std::move(params)) {}
};

// Process-wide switch (not thread-local: worker threads run ops too).
void set_check_numerics(bool on);

// Turns checking on (or off) in its scope; restores the previous state.
class CheckNumerics {
 public:
  explicit CheckNumerics(bool on = true);
  ~CheckNumerics();
  CheckNumerics(const CheckNumerics&) = delete;
  CheckNumerics& operator=(const CheckNumerics&) = delete;

 private:
  bool prev_;
};

// Range of a tensor's finite values and its NaN/Inf counts, as printed in reports: "(2 x 3) min -1 max 4,
// 1 NaN, 0 Inf". Shared by the training loop's reports.
template <class S>
std::string describe_tensor(const Tensor<S>& t);

// Names of the parameters (named leaves) reachable from `vars` through the recorded graph, sorted.
template <class S>
std::vector<std::string> parameters_involved(const std::vector<Var<S>>& vars);

}  // namespace mneu::ad
