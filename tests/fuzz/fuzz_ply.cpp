// libFuzzer target: the PLY reader (ASCII and binary, any element layout).
#include <mneu/mesh/ply.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::parse_ply(mneu::fuzz::as_view(data, size), "fuzz.ply"); });
}
