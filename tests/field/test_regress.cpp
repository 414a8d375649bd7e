// tests/field/test_regress.cpp: checkpoints (.pth: zip + pickle + storages), mneu model files and
// JSON (transforms files, model configurations) found by fuzzing or written to probe the readers'
// limits, under tests/data/regress/{pth,safetensors,json}/.
#include <doctest/doctest.h>

#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include "regress_util.hpp"

namespace test_regress {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
namespace fs = std::filesystem;

TEST_CASE("regressions: NeuS checkpoints are imported or rejected with mneu::Error") {
  CHECK(regress::each("pth", [](const std::string& p) { (void)import_neus_checkpoint(p); }) > 0);
}

TEST_CASE("regressions: model files are loaded or rejected with mneu::Error") {
  regress::each("safetensors", [](const std::string& p) {
    const std::string b = read_file(p);
    if (b.rfind("PK", 0) != 0) (void)load_model(p);
  });
}

TEST_CASE("regressions: transforms files and model configurations are read or rejected with mneu::Error") {
  const fs::path dir = fs::temp_directory_path() / ("mneu_regress_json_" + std::to_string(getpid()));
  fs::create_directories(dir);
  regress::each("json", [&](const std::string& p) {
    fs::copy_file(p, dir / "transforms_train.json", fs::copy_options::overwrite_existing);
    try {
      (void)read_nerf_synthetic(dir.string(), "train");
    } catch (const Error&) {
    }
    const nlohmann::json j = nlohmann::json::parse(read_file(p), nullptr, false);
    if (!j.is_discarded()) (void)model_config_from_json(j, p);
  });
  fs::remove_all(dir);
}

}  // namespace test_regress
