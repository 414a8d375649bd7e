#pragma once
// autodiff/numerics.hpp: the checked-numerics mode of the tape (mneu --check-numerics).
//
// When on, make_op (var.hpp) tests every op's output, and every adjoint a backward rule returns, for
// NaN and Inf; the first bad tensor throws NumericsError. Its message names the op (and, inside
// backward, the op whose rule was running), the output's shape and NaN/Inf counts, each input's shape
// and finite range (min, max, NaN and Inf counts) and the named parameters the inputs depend on.
// The check is scoped to a NumericsCheck the caller owns and installs (below); without one, the only
// cost is one thread-local load per op.
#include <atomic>
#include <cstddef>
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

// A numerics check the caller owns. Installing it (NumericsScope) turns checking on for the installing
// thread and for the tasks that thread starts through parallel_chunks, and for nothing else: two
// computations in one process (two embedders, two threads) each see only their own. It counts the
// tensors it checked (outputs and adjoints), so a caller can see that it was in force.
class NumericsCheck {
 public:
  NumericsCheck() = default;
  NumericsCheck(const NumericsCheck&) = delete;
  NumericsCheck& operator=(const NumericsCheck&) = delete;
  std::size_t tensors_checked() const { return checked_.load(std::memory_order_relaxed); }

 private:
  friend void numerics_detail::count_checked(const NumericsCheck*);
  mutable std::atomic<std::size_t> checked_{0};
};

// Installs `check` (nullptr: none, checking off) on the calling thread for its lifetime; the thread's
// previous one comes back after. The check must outlive the scope.
class NumericsScope {
 public:
  explicit NumericsScope(const NumericsCheck* check);
  ~NumericsScope();
  NumericsScope(const NumericsScope&) = delete;
  NumericsScope& operator=(const NumericsScope&) = delete;

 private:
  const void* prev_;
};

// Turns checking on (or off) on this thread in its scope with a check of its own; restores the
// previous state after.
class CheckNumerics {
 public:
  explicit CheckNumerics(bool on = true) : scope_(on ? &check_ : nullptr) {}
  const NumericsCheck& check() const { return check_; }

 private:
  NumericsCheck check_;
  NumericsScope scope_;
};

// Range of a tensor's finite values and its NaN/Inf counts, as printed in reports: "(2 x 3) min -1 max 4,
// 1 NaN, 0 Inf". Shared by the training loop's reports.
template <class S>
std::string describe_tensor(const Tensor<S>& t);

// Names of the parameters (named leaves) reachable from `vars` through the recorded graph, sorted.
template <class S>
std::vector<std::string> parameters_involved(const std::vector<Var<S>>& vars);

}  // namespace mneu::ad
