// libFuzzer target: the PNG reader (libpng with mneu's error and size handling).
#include <mneu/core/image.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string p = mneu::fuzz::write_scratch("fuzz.png", mneu::fuzz::as_view(data, size));
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::read_png(p); });
}
