#pragma once
// core/sysinfo.hpp: process facts for benchmarks and progress lines.
#include <cstdint>

namespace mneu {

// Peak resident set size of this process so far, in bytes (getrusage ru_maxrss).
std::uint64_t peak_rss_bytes();
// Current resident set size in bytes (/proc/self/statm), 0 if unknown.
std::uint64_t current_rss_bytes();
// Monotonic clock in seconds.
double now_seconds();

}  // namespace mneu
