#pragma once
// core/sysinfo.hpp: process facts for benchmarks and progress lines.
#include <cstdint>

namespace mneu {

// Peak resident set size of this process so far, in bytes (getrusage ru_maxrss).
std::uint64_t peak_rss_bytes();
// Current resident set size in bytes (/proc/self/statm), 0 if unknown.
std::uint64_t current_rss_bytes();
// Hands the allocator's free memory back to the system (glibc: malloc_trim, which also releases the
// free pages inside its heaps; elsewhere nothing). For a step that frees a large working set it has
// replaced: the CLI keeps blocks up to 512 MB in the heap (tools/cli/main.cpp), so without this their
// pages would stay resident while the replacement is written.
void release_free_memory();
// Monotonic clock in seconds.
double now_seconds();
// CPU time of the whole process (all threads) in seconds: on a shared machine, the time this process
// actually ran, whatever others took.
double process_cpu_seconds();

// The floating-point peak this build can reach: single-precision FLOP/s (in G) of fused multiply-adds of
// the widest vectors the build targets (AVX-512, AVX2+FMA, else 16-byte multiply and add), measured by a
// loop that touches no memory, on `threads` threads at once (summed), best of a few repetitions lasting
// about `seconds` in all. The reference the network kernel's figures are stated against.
double fma_peak_gflops(int threads, double seconds = 0.3);
// The vector unit that loop used: "avx512", "avx2" or "generic".
const char* fma_peak_isa();

}  // namespace mneu
