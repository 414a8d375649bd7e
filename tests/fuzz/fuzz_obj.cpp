// libFuzzer target: the OBJ reader (vertex colours, polygons, negative indices).
#include <mneu/mesh/obj.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::parse_obj(mneu::fuzz::as_view(data, size), "fuzz.obj"); });
}
