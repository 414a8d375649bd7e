#include <mneu/core/sysinfo.hpp>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <thread>
#include <vector>
#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__))
#include <immintrin.h>
#endif
#include <ctime>
#include <sys/resource.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <unistd.h>

namespace mneu {

void release_free_memory() {
#if defined(__GLIBC__)
  malloc_trim(0);
#endif
}

std::uint64_t peak_rss_bytes() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return std::uint64_t(u.ru_maxrss) * 1024;  // Linux reports kilobytes
}

std::uint64_t current_rss_bytes() {
  FILE* f = std::fopen("/proc/self/statm", "r");
  if (!f) return 0;
  unsigned long size = 0, resident = 0;
  const int n = std::fscanf(f, "%lu %lu", &size, &resident);
  std::fclose(f);
  return n == 2 ? std::uint64_t(resident) * std::uint64_t(sysconf(_SC_PAGESIZE)) : 0;
}

double now_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

namespace {

// kAcc independent chains of a = a * m + c on registers: enough in flight to cover the FMA latency on
// every port. Returns a value that depends on every chain, so the loop is kept.
constexpr int kAcc = 24;
#if defined(__AVX512F__)
using PeakV = __m512;
constexpr int kLanes = 16, kFlopsPerOp = 2;
constexpr const char* kPeakIsa = "avx512";
inline PeakV peak_set1(float v) { return _mm512_set1_ps(v); }
inline PeakV peak_step(PeakV a, PeakV m, PeakV c) { return _mm512_fmadd_ps(a, m, c); }
inline float peak_lane0(PeakV v) { return _mm512_cvtss_f32(v); }
#elif defined(__AVX2__) && defined(__FMA__)
using PeakV = __m256;
constexpr int kLanes = 8, kFlopsPerOp = 2;
constexpr const char* kPeakIsa = "avx2";
inline PeakV peak_set1(float v) { return _mm256_set1_ps(v); }
inline PeakV peak_step(PeakV a, PeakV m, PeakV c) { return _mm256_fmadd_ps(a, m, c); }
inline float peak_lane0(PeakV v) { return _mm256_cvtss_f32(v); }
#else
typedef float PeakV __attribute__((vector_size(16)));
constexpr int kLanes = 4, kFlopsPerOp = 2;  // a multiply and an add
constexpr const char* kPeakIsa = "generic";
inline PeakV peak_set1(float v) { return PeakV{} + v; }
inline PeakV peak_step(PeakV a, PeakV m, PeakV c) { return a * m + c; }
inline float peak_lane0(PeakV v) { return v[0]; }
#endif

__attribute__((noinline)) float fma_chains(long iters) {
  PeakV a[kAcc];
  for (int i = 0; i < kAcc; ++i) a[i] = peak_set1(1.f + float(i) * 1e-7f);
  const PeakV m = peak_set1(0.9999999f), c = peak_set1(1e-7f);
  for (long it = 0; it < iters; ++it) {
#pragma GCC unroll 24
    for (int i = 0; i < kAcc; ++i) a[i] = peak_step(a[i], m, c);
  }
  float s = 0;
  for (int i = 0; i < kAcc; ++i) s += peak_lane0(a[i]);
  return s;
}

}  // namespace

double fma_peak_gflops(int threads, double seconds) {
  threads = std::max(threads, 1);
  const long iters = 20000;  // ~15 MFLOP per thread per repetition: a few hundred microseconds
  const double flops = double(iters) * kAcc * kLanes * kFlopsPerOp * threads;
  std::atomic<float> sink{0.f};
  double best = 0;
  const double t_end = now_seconds() + seconds;
  for (int rep = 0; rep < 3 || (now_seconds() < t_end && rep < 1000); ++rep) {
    std::atomic<int> ready{0};
    std::atomic<bool> go{false};
    auto body = [&] {
      ready.fetch_add(1);
      while (!go.load(std::memory_order_acquire)) std::this_thread::yield();
      sink.store(fma_chains(iters), std::memory_order_relaxed);
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(body);
    while (ready.load() < threads - 1) std::this_thread::yield();
    const double t0 = now_seconds();
    go.store(true, std::memory_order_release);
    sink.store(fma_chains(iters), std::memory_order_relaxed);
    for (auto& th : pool) th.join();
    const double dt = now_seconds() - t0;
    if (dt > 0) best = std::max(best, flops / dt * 1e-9);
  }
  return best;
}

double process_cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

const char* fma_peak_isa() { return kPeakIsa; }

}  // namespace mneu
