#include <mneu/core/parallel.hpp>

#include <mutex>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/parallel_for.h>
#if defined(__SSE__) || defined(__x86_64__)
#include <xmmintrin.h>
#define MNEU_HAVE_MXCSR 1
#endif

namespace mneu {

namespace {
#ifdef MNEU_HAVE_MXCSR
constexpr unsigned kFtzDaz = 0x8040u;  // MXCSR bit 15: flush to zero; bit 6: denormals are zero
#endif

// Installs a TaskContext on this thread for its lifetime, restoring the thread's own after.
class ContextScope {
 public:
  explicit ContextScope(const TaskContext& c) : prev_(task_context()) { task_context() = c; }
  ~ContextScope() { task_context() = prev_; }
  ContextScope(const ContextScope&) = delete;
  ContextScope& operator=(const ContextScope&) = delete;

 private:
  TaskContext prev_;
};
}  // namespace

FloatModeScope::FloatModeScope() {
#ifdef MNEU_HAVE_MXCSR
  prev_ = _mm_getcsr();
  _mm_setcsr(prev_ | kFtzDaz);
#else
  prev_ = 0;
#endif
}

FloatModeScope::~FloatModeScope() {
#ifdef MNEU_HAVE_MXCSR
  _mm_setcsr((_mm_getcsr() & ~kFtzDaz) | (prev_ & kFtzDaz));
#endif
}

struct ThreadScope::Impl {
  std::unique_ptr<tbb::global_control> control;
};

ThreadScope::ThreadScope(int threads) : impl_(std::make_unique<Impl>()) {
  threads_ = threads > 0 ? threads : tbb::info::default_concurrency();
  impl_->control = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                         static_cast<std::size_t>(threads_));
}
ThreadScope::~ThreadScope() = default;

int current_threads() {
  return static_cast<int>(tbb::global_control::active_value(tbb::global_control::max_allowed_parallelism));
}

void parallel_chunks(std::size_t n, std::size_t chunk,
                     const std::function<void(std::size_t, std::size_t, std::size_t)>& fn) {
  if (n == 0) return;
  if (chunk == 0) chunk = n;
  const std::size_t nc = num_chunks(n, chunk);
  if (nc == 1) {
    FloatModeScope fp;
    fn(0, n, 0);
    return;
  }
  const TaskContext ctx = task_context();
  // simple_partitioner with grain 1: one task per chunk; which thread runs it does not change its result.
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, nc, 1),
      [&](const tbb::blocked_range<std::size_t>& r) {
        FloatModeScope fp;
        ContextScope cs(ctx);
        for (std::size_t c = r.begin(); c < r.end(); ++c) {
          const std::size_t b = c * chunk, e = std::min(n, b + chunk);
          fn(b, e, c);
        }
      },
      tbb::simple_partitioner());
}

void parallel_chunks(std::size_t n, std::size_t chunk, const std::function<void(std::int64_t, std::int64_t)>& progress,
                     const std::function<void(std::size_t, std::size_t, std::size_t)>& fn) {
  if (!progress) return parallel_chunks(n, chunk, fn);
  std::mutex mutex;
  std::int64_t done = 0;
  parallel_chunks(n, chunk, [&](std::size_t b, std::size_t e, std::size_t c) {
    fn(b, e, c);
    std::lock_guard<std::mutex> lock(mutex);
    done += std::int64_t(e - b);
    progress(done, std::int64_t(n));
  });
}

}  // namespace mneu
