#pragma once
// core/random.hpp: the one random stream of mneu, counter-based and keyed by (seed, stage, step, chunk).
//
// Results must not depend on the thread count or on how much was drawn before (DESIGN.md,
// "Determinism"): so a stream is not a generator passed along but a key. Random(seed, stage, step, chunk)
// names the draws of one chunk of one step of one stage of a run; its i-th value is
// splitmix64(key + (i + 1) * golden), the splitmix64 finaliser of Steele, Lea and Flood ("Fast
// splittable pseudorandom number generators", OOPSLA 2014), whose output passes BigCrush. The key mixes
// the four parts through the same finaliser, one part at a time, so nearby seeds, steps or chunks give
// unrelated streams. A stage is any 64-bit constant; random_stage("name") makes one from a name.
// std:: distributions are avoided on purpose: they differ between standard libraries.
#include <cstdint>

namespace mneu {

// The splitmix64 finaliser: a bijection of 64-bit words with good avalanche.
constexpr std::uint64_t splitmix64(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// A stage key from its name (FNV-1a), e.g. random_stage("eikonal points").
constexpr std::uint64_t random_stage(const char* name) {
  std::uint64_t h = 0xCBF29CE484222325ull;
  for (const char* p = name; *p; ++p) h = (h ^ std::uint64_t(static_cast<unsigned char>(*p))) * 0x100000001B3ull;
  return h;
}

class Random {
 public:
  static constexpr std::uint64_t kGolden = 0x9E3779B97F4A7C15ull;

  constexpr Random(std::uint64_t seed, std::uint64_t stage, std::uint64_t step = 0, std::uint64_t chunk = 0)
      : key_(splitmix64(splitmix64(splitmix64(splitmix64(seed + kGolden) ^ stage) ^ step) ^ chunk)) {}

  // The next 64 random bits.
  constexpr std::uint64_t next() { return splitmix64(key_ + ++count_ * kGolden); }
  // Uniform in [0, 1), 53 random bits.
  constexpr double uniform() { return double(next() >> 11) * 0x1.0p-53; }
  // Uniform in [lo, hi).
  constexpr double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Uniform integer in [0, n), n >= 1 (the high word of a 64 x 64-bit product: bias below n / 2^64).
  constexpr std::uint64_t below(std::uint64_t n) {
    return std::uint64_t((static_cast<unsigned __int128>(next()) * n) >> 64);
  }
  // How many values were drawn.
  constexpr std::uint64_t count() const { return count_; }

 private:
  std::uint64_t key_;
  std::uint64_t count_ = 0;
};

}  // namespace mneu
