// libFuzzer target: the JSON readers: a NeRF-synthetic transforms_train.json (cameras, intrinsics and
// frame list; the images it names do not exist, so a valid file ends at the first image) and the model
// configuration of mneu model files.
#include <nlohmann/json.hpp>

#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include "fuzz_util.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const auto text = mneu::fuzz::as_view(data, size);
  mneu::fuzz::write_scratch("transforms_train.json", text);
  mneu::fuzz::fuzz_guard([&] { (void)mneu::read_nerf_synthetic(mneu::fuzz::scratch_dir().string(), "train"); });
  // The model-config parser gets any document nlohmann accepts (its own parse errors are not ours).
  const nlohmann::json j = nlohmann::json::parse(text.begin(), text.end(), nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return 0;
  return mneu::fuzz::fuzz_guard([&] { (void)mneu::model_config_from_json(j, "fuzz.json"); });
}
