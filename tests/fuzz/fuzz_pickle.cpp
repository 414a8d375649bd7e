// libFuzzer target: the restricted unpickler alone (opcodes, memo, globals, nesting limits), which a
// checkpoint reaches only behind a valid zip.
#include <mneu/core/pickle.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return mneu::fuzz::fuzz_guard([&] {
    const auto v = mneu::pickle::unpickle(mneu::fuzz::as_view(data, size), "fuzz.pkl", "data.pkl");
    if (v) (void)v->describe();
  });
}
