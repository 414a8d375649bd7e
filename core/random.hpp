#pragma once
// core/random.hpp: splitmix64 (Steele, Lea and Flood, "Fast splittable pseudorandom number generators",
// 2014), the portable stream every random draw in mneu is built from (std:: distributions differ between
// standard libraries). Streams are counter-based: a state is derived from (seed, stage, step, chunk) by
// the caller, never from a thread.
#include <cstdint>

namespace mneu {

inline constexpr std::uint64_t kSplitmixGamma = 0x9E3779B97F4A7C15ull;  // the golden-ratio increment

// splitmix64's output function: a bijective mix of the 64 bits of z.
inline std::uint64_t splitmix64_mix(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// The next value of the stream whose state is `state` (advanced by the gamma, then mixed).
inline std::uint64_t splitmix64_next(std::uint64_t& state) { return splitmix64_mix(state += kSplitmixGamma); }

// Uniform in [0, 1) from the top 53 bits of x.
inline double unit_double(std::uint64_t x) { return double(x >> 11) * 0x1.0p-53; }

}  // namespace mneu
