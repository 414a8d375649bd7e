#pragma once
// core/parallel.hpp: TBB threading with results independent of the thread count (DESIGN.md).
//
// Work is cut into fixed-size chunks (the chunk size never depends on the number of threads); each chunk
// is one task; reductions add per-chunk partial results in chunk order. FTZ/DAZ is set in every worker
// (denormals in softplus tails would otherwise cost 100x), including the calling thread.
#include <cstddef>
#include <functional>
#include <memory>
#include <vector>

namespace mneu {

// Owns the process's TBB configuration: worker count and the FTZ/DAZ observer; it also raises glibc's
// mmap threshold so that large temporaries are reused rather than page-faulted in on every op. Create one in main()
// (the CLI does, from --threads); 0 means all cores. Library calls work without one (TBB's default
// arena; the calling thread's FTZ/DAZ is then set on first use of parallel_chunks).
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

// Sets flush-to-zero and denormals-are-zero on the calling thread.
void set_ftz_daz();

// Number of threads TBB will use now.
int current_threads();

// Calls fn(begin, end, chunk_index) for each chunk [begin, end) of [0, n) of `chunk` rows, in parallel.
void parallel_chunks(std::size_t n, std::size_t chunk,
                     const std::function<void(std::size_t, std::size_t, std::size_t)>& fn);

inline std::size_t num_chunks(std::size_t n, std::size_t chunk) { return (n + chunk - 1) / chunk; }

}  // namespace mneu
