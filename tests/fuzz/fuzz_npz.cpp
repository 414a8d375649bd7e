// libFuzzer target: .npz archives (zip with stored and deflated members, zip64 records, .npy members).
#include <mneu/core/npy.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string p = mneu::fuzz::write_scratch("fuzz.npz", mneu::fuzz::as_view(data, size));
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::read_npz(p); });
}
