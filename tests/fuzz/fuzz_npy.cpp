// libFuzzer target: .npy headers and payloads (dtypes, byte order, Fortran order, shapes).
#include <mneu/core/npy.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::parse_npy(mneu::fuzz::as_view(data, size), "fuzz.npy"); });
}
