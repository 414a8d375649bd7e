#include <mneu/core/parallel.hpp>

#include <tbb/blocked_range.h>
#include <tbb/global_control.h>
#include <tbb/info.h>
#include <tbb/parallel_for.h>
#include <tbb/task_scheduler_observer.h>
#include <malloc.h>
#include <xmmintrin.h>
#include <pmmintrin.h>

namespace mneu {

void set_ftz_daz() {
  _MM_SET_FLUSH_ZERO_MODE(_MM_FLUSH_ZERO_ON);
  _MM_SET_DENORMALS_ZERO_MODE(_MM_DENORMALS_ZERO_ON);
}

namespace {
struct FtzObserver : tbb::task_scheduler_observer {
  FtzObserver() { observe(true); }
  ~FtzObserver() override { observe(false); }
  void on_scheduler_entry(bool) override { set_ftz_daz(); }
};
}  // namespace

struct ThreadScope::Impl {
  std::unique_ptr<tbb::global_control> control;
  FtzObserver observer;
};

ThreadScope::ThreadScope(int threads) : impl_(std::make_unique<Impl>()) {
  // Batches allocate and free many 0.1-10 MB temporaries; glibc would mmap and unmap each one and
  // page-fault it back in (a quarter of a training step's time). Keep such blocks in the heap.
  mallopt(M_MMAP_THRESHOLD, 512 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  threads_ = threads > 0 ? threads : tbb::info::default_concurrency();
  impl_->control = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                         static_cast<std::size_t>(threads_));
  set_ftz_daz();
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
  set_ftz_daz();
  if (nc == 1) {
    fn(0, n, 0);
    return;
  }
  // simple_partitioner with grain 1: one task per chunk; which thread runs it does not change its result.
  tbb::parallel_for(
      tbb::blocked_range<std::size_t>(0, nc, 1),
      [&](const tbb::blocked_range<std::size_t>& r) {
        set_ftz_daz();
        for (std::size_t c = r.begin(); c < r.end(); ++c) {
          const std::size_t b = c * chunk, e = std::min(n, b + chunk);
          fn(b, e, c);
        }
      },
      tbb::simple_partitioner());
}

}  // namespace mneu
