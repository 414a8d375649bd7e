// libFuzzer target: an official NeuS checkpoint (zip archive + restricted pickle + tensor storages)
// imported as a model, as `mneu import` and every model argument do.
#include <mneu/field/model.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mneu::fuzz::fuzz_guard([&] {
    (void)mneu::import_neus_checkpoint_bytes(std::string(mneu::fuzz::as_view(data, size)), "fuzz.pth");
  });
}
