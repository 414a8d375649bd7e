#pragma once
// tests/fuzz/fuzz_util.hpp: what every libFuzzer target shares (tools/fuzz.sh builds and runs them).
//
// A reader may reject an input only by throwing mneu::Error (one clear message). Anything else is a
// finding: a crash or sanitizer report, a hang, an allocation beyond libFuzzer's -malloc_limit_mb, or
// an exception of another type (it would reach the user as a message without file and place) -
// fuzz_guard aborts on those so that libFuzzer saves the input.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>
#include <string_view>

#include <mneu/core/error.hpp>

namespace mneu::fuzz {

template <class F>
int fuzz_guard(F&& f) {
  try {
    f();
  } catch (const mneu::Error&) {
    // the expected rejection
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: an exception other than mneu::Error escaped the reader: %s\n", e.what());
    std::abort();
  }
  return 0;
}

inline std::string_view as_view(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// A per-process scratch directory for readers that take a path (PNG, .npz, dataset folders).
inline const std::filesystem::path& scratch_dir() {
  static const std::filesystem::path d = [] {
    auto p = std::filesystem::temp_directory_path() / ("mneu_fuzz_" + std::to_string(::getpid()));
    std::filesystem::create_directories(p);
    return p;
  }();
  return d;
}

// Writes the input to scratch_dir()/name and returns the path.
inline std::string write_scratch(const std::string& name, std::string_view bytes) {
  const auto p = scratch_dir() / name;
  std::FILE* f = std::fopen(p.c_str(), "wb");
  if (!f) std::abort();
  if (!bytes.empty() && std::fwrite(bytes.data(), 1, bytes.size(), f) != bytes.size()) std::abort();
  std::fclose(f);
  return p.string();
}

}  // namespace mneu::fuzz
