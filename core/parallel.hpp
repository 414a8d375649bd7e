#pragma once
// core/parallel.hpp: TBB threading with results independent of the thread count (DESIGN.md).
//
// Work is cut into fixed-size chunks (the chunk size never depends on the number of threads); each chunk
// is one task; reductions add per-chunk partial results in chunk order.
//
// No process state leaks to a program that embeds mneu: each task runs with flush-to-zero and
// denormals-are-zero (denormals in softplus tails would otherwise cost 100x) and restores the thread's
// previous modes when it ends, on the calling thread and on TBB's workers alike; the caller's
// TaskContext (below) is carried into every task and the worker's own restored afterwards.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

namespace mneu {

// Sets the TBB worker count for its lifetime (0 = all cores) and restores the previous limit after.
// Create one in main() (the CLI does, from --threads); library calls work without one (TBB's default
// arena).
class ThreadScope {
 public:
  explicit ThreadScope(int threads = 0);
  ~ThreadScope();
  ThreadScope(const ThreadScope&) = delete;
  ThreadScope& operator=(const ThreadScope&) = delete;
  int threads() const { return threads_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  int threads_;
};

// Flush-to-zero and denormals-are-zero on the calling thread for the guard's lifetime; the thread's
// previous modes come back when it ends (the other MXCSR bits, exception flags included, are left as the
// computation made them). No effect where the target has no such modes.
class FloatModeScope {
 public:
  FloatModeScope();
  ~FloatModeScope();
  FloatModeScope(const FloatModeScope&) = delete;
  FloatModeScope& operator=(const FloatModeScope&) = delete;

 private:
  unsigned prev_;
};

// Per-thread state that parallel_chunks carries from the thread that starts the work into each of its
// tasks. Layers above own what the pointers mean and install them with their own guards (the numerics
// check of autodiff/numerics.hpp); core only copies them.
struct TaskContext {
  const void* numerics = nullptr;
};
inline TaskContext& task_context() {  // the calling thread's
  thread_local TaskContext c;
  return c;
}

// Number of threads TBB will use now.
int current_threads();

// Calls fn(begin, end, chunk_index) for each chunk [begin, end) of [0, n) of `chunk` rows, in parallel.
void parallel_chunks(std::size_t n, std::size_t chunk,
                     const std::function<void(std::size_t, std::size_t, std::size_t)>& fn);

// The same, reporting progress: after each chunk, progress(rows done so far, n), one call at a time
// (under a lock; chunks finish in an order that varies from run to run, the counts only grow). An empty
// progress is plain parallel_chunks.
void parallel_chunks(std::size_t n, std::size_t chunk, const std::function<void(std::int64_t, std::int64_t)>& progress,
                     const std::function<void(std::size_t, std::size_t, std::size_t)>& fn);

inline std::size_t num_chunks(std::size_t n, std::size_t chunk) { return (n + chunk - 1) / chunk; }

}  // namespace mneu
