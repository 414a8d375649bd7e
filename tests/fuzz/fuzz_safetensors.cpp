// libFuzzer target: safetensors files, parsed and then loaded as an mneu model (its config JSON in the
// metadata, tensor names, shapes and dtypes checked against it).
#include <mneu/core/safetensors.hpp>
#include <mneu/field/model.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto bytes = mneu::fuzz::as_view(data, size);
  mneu::fuzz::fuzz_guard([&] { (void)mneu::parse_safetensors(bytes, "fuzz.safetensors"); });
  // load_model reads a path; a leading "PK" would route to the checkpoint reader (fuzz_pth covers it).
  if (size >= 2 && data[0] == 'P' && data[1] == 'K') return 0;
  const std::string p = mneu::fuzz::write_scratch("fuzz.safetensors", bytes);
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::load_model(p); });
}
