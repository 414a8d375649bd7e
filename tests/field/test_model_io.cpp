// tests/field/test_model_io.cpp: mneu's model file and official checkpoints: round trips and errors.
#include <doctest/doctest.h>

#include <nlohmann/json.hpp>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <unistd.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/safetensors.hpp>
#include <mneu/field/model.hpp>

namespace test_model_io {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
namespace fs = std::filesystem;

namespace {

const std::string kDir = std::string(MNEU_TEST_DATA) + "/neus/";

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("mneu_test_model_io_" + std::to_string(::getpid()));
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  std::string file(const std::string& name) const { return (path / name).string(); }
};

void check_same_params(const NeusModel& a, const NeusModel& b) {
  REQUIRE(a.params().all().size() == b.params().all().size());
  for (std::size_t i = 0; i < a.params().all().size(); ++i) {
    const auto& pa = a.params().all()[i];
    const auto& pb = b.params().all()[i];
    CAPTURE(pa.name());
    CHECK(pa.name() == pb.name());
    REQUIRE(pa.value().rows() == pb.value().rows());
    REQUIRE(pa.value().cols() == pb.value().cols());
    CHECK(std::memcmp(pa.value().data(), pb.value().data(), sizeof(float) * std::size_t(pa.value().size())) == 0);
  }
}

// The Error thrown by load_model(path), which must be one.
Error load_error(const std::string& path, const LoadOptions& opt = {}) {
  try {
    load_model(path, opt);
  } catch (const Error& e) {
    return e;
  }
  FAIL("load_model(" << path << ") did not throw");
  return Error("");
}

// A saved small model's safetensors, for editing into bad files.
SafeTensors small_model_file(const TempDir& t) {
  const NeusModel m(ModelConfig::small(), 5);
  save_model(m, t.file("good.safetensors"));
  return read_safetensors(t.file("good.safetensors"));
}

}  // namespace

TEST_CASE("a saved model loads back bit for bit with the same config") {
  TempDir t;
  ModelConfig cfg = ModelConfig::small();
  cfg.sdf.scale = 3.f;
  cfg.scale_mat(0, 0) = 2.5;
  cfg.scale_mat(1, 3) = -0.125;
  cfg.color_order = "bgr";
  cfg.variance_init = 0.123456789f;
  NeusModel m(cfg, 9);
  // Parameters that are not an init (so that nothing is recomputed on load).
  for (const auto& p : m.params().all()) p.node->value.array() += 0.01f * float(p.value().size() % 7);
  save_model(m, t.file("m.safetensors"));
  const NeusModel back = load_model(t.file("m.safetensors"));
  CHECK(model_config_to_string(back.config()) == model_config_to_string(m.config()));
  CHECK(back.config().scale_mat == cfg.scale_mat);
  CHECK(back.config().variance_init == cfg.variance_init);
  check_same_params(m, back);

  SUBCASE("an imported checkpoint saved as mneu's file round-trips too") {
    LoadOptions opt;
    opt.scale = 1.5f;
    const NeusModel ck = load_model(kDir + "ckpt_001000.pth", opt);
    save_model(ck, t.file("ck.safetensors"));
    const NeusModel ck2 = load_model(t.file("ck.safetensors"));
    CHECK(ck2.config().color_order == "bgr");
    CHECK(ck2.config().sdf.scale == 1.5f);
    CHECK(ck2.has_background());
    check_same_params(ck, ck2);
  }
}

TEST_CASE("the model file is documented safetensors: format, config JSON, natural shapes") {
  TempDir t;
  const SafeTensors st = small_model_file(t);
  CHECK(st.metadata.at("format") == "mneu-model-1");
  const auto j = nlohmann::json::parse(st.metadata.at("mneu_config"));
  CHECK(j.at("sdf").at("d_hidden") == 64);
  CHECK(j.at("nerf").at("enabled") == false);
  CHECK(st.tensors.at("sdf.lin0.weight_v").shape == std::vector<std::int64_t>{64, 39});
  CHECK(st.tensors.at("sdf.lin0.weight_g").shape == std::vector<std::int64_t>{64, 1});
  CHECK(st.tensors.at("sdf.lin0.bias").shape == std::vector<std::int64_t>{64});
  CHECK(st.tensors.at("variance").shape.empty());
  CHECK(st.tensors.at("color.lin0.weight_v").shape == std::vector<std::int64_t>{64, 97});
  for (const auto& [name, tensor] : st.tensors) CHECK(tensor.dtype == "F32");
}

TEST_CASE("config JSON rejects unknown keys and wrong types, naming the key") {
  const std::string good = model_config_to_string(ModelConfig::neus());
  CHECK(model_config_to_string(model_config_from_string(good, "x")) == good);
  auto err = [](const std::string& text) {
    try {
      model_config_from_string(text, "cfg.json");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  CHECK(err(R"({"sdf": {"d_hiden": 64}})").find("sdf.d_hiden: unknown key") != std::string::npos);
  CHECK(err(R"({"sdf": {"d_hidden": "64"}})").find("sdf.d_hidden: expected an integer") != std::string::npos);
  CHECK(err(R"({"color_order": "rbg"})").find("color_order") != std::string::npos);
  CHECK(err(R"({"color": {"d_feature": 10}})").find("color.d_feature") != std::string::npos);
  CHECK(err("{").find("not valid JSON") != std::string::npos);
}

TEST_CASE("loading a model file with a missing tensor names the file, the tensor and its expected shape") {
  TempDir t;
  SafeTensors st = small_model_file(t);
  st.tensors.erase("color.lin1.bias");
  write_safetensors(t.file("missing.safetensors"), st);
  const Error e = load_error(t.file("missing.safetensors"));
  CHECK(e.file == t.file("missing.safetensors"));
  CHECK(e.where == "color.lin1.bias");
  CHECK(e.detail.find("missing tensor color.lin1.bias F32 [64]") != std::string::npos);
}

TEST_CASE("loading a model file with an unexpected tensor lists it") {
  TempDir t;
  SafeTensors st = small_model_file(t);
  const float x[2] = {1, 2};
  st.tensors["sdf.lin9.weight_v"] = st_from_f32(x, {1, 2});
  st.tensors["nerf.alpha_linear.bias"] = st_from_f32(x, {1});
  write_safetensors(t.file("extra.safetensors"), st);
  const Error e = load_error(t.file("extra.safetensors"));
  CHECK(e.file == t.file("extra.safetensors"));
  CHECK(e.detail.find("unexpected tensors nerf.alpha_linear.bias, sdf.lin9.weight_v") != std::string::npos);
}

TEST_CASE("loading a model file with a wrong shape or dtype names the tensor, expected and found") {
  TempDir t;
  SafeTensors st = small_model_file(t);
  SUBCASE("shape") {
    std::vector<float> z(64 * 40, 0.f);
    st.tensors["sdf.lin0.weight_v"] = st_from_f32(z.data(), {64, 40});
    write_safetensors(t.file("shape.safetensors"), st);
    const Error e = load_error(t.file("shape.safetensors"));
    CHECK(e.where == "sdf.lin0.weight_v");
    CHECK(e.detail.find("shape [64, 40], expected [64, 39]") != std::string::npos);
  }
  SUBCASE("dtype") {
    std::vector<double> z(64, 0.0);
    st.tensors["sdf.lin0.bias"] = st_from_f64(z.data(), {64});
    write_safetensors(t.file("dtype.safetensors"), st);
    const Error e = load_error(t.file("dtype.safetensors"));
    CHECK(e.where == "sdf.lin0.bias");
    CHECK(e.detail.find("dtype F64, expected F32 [64]") != std::string::npos);
  }
  SUBCASE("variance must be 0-dim") {
    const float v = 0.3f;
    st.tensors["variance"] = st_from_f32(&v, {1});
    write_safetensors(t.file("var.safetensors"), st);
    const Error e = load_error(t.file("var.safetensors"));
    CHECK(e.where == "variance");
    CHECK(e.detail.find("shape [1], expected []") != std::string::npos);
  }
  SUBCASE("format") {
    st.metadata["format"] = "something-else";
    write_safetensors(t.file("fmt.safetensors"), st);
    CHECK(load_error(t.file("fmt.safetensors")).where == "__metadata__.format");
  }
  SUBCASE("a bad config in the metadata") {
    st.metadata["mneu_config"] = R"({"sdf": {"n_layers": 0}})";
    write_safetensors(t.file("cfg.safetensors"), st);
    const Error e = load_error(t.file("cfg.safetensors"));
    CHECK(e.where.find("__metadata__.mneu_config") == 0);
    CHECK(e.detail.find("n_layers") != std::string::npos);
  }
  SUBCASE("a scale that contradicts the file") {
    LoadOptions opt;
    opt.scale = 3.f;
    CHECK(load_error(t.file("good.safetensors"), opt).where == "sdf.scale");
  }
}

TEST_CASE("a .pth that is not a NeuS checkpoint is an Error naming the missing state dict") {
  const Error e = load_error(kDir + "not_neus.pth");
  CHECK(e.file == kDir + "not_neus.pth");
  CHECK(e.where == "sdf_network_fine");
  CHECK(e.detail.find("not a NeuS checkpoint") != std::string::npos);
  CHECK(e.detail.find("'model'") != std::string::npos);
}

TEST_CASE("a checkpoint with a mismatched shape is an Error naming the tensor, expected and found") {
  SUBCASE("weight_g of the wrong rank") {
    const Error e = load_error(kDir + "bad_shape.pth");
    CHECK(e.file == kDir + "bad_shape.pth");
    CHECK(e.where == "sdf_network_fine.lin2.weight_g");
    CHECK(e.detail.find("shape [48], expected [48, 1]") != std::string::npos);
  }
  SUBCASE("a colour input width that fits no architecture") {
    const Error e = load_error(kDir + "bad_color.pth");
    CHECK(e.where == "color_network_fine.lin0.weight_v");
    CHECK(e.detail.find("input width 51") != std::string::npos);
  }
}

TEST_CASE("a truncated .pth and a file that is no model are Errors naming the file") {
  TempDir t;
  const std::string bytes = read_file(kDir + "ckpt_001000.pth");
  for (std::size_t n : {bytes.size() / 2, bytes.size() - 10, std::size_t(100)}) {
    CAPTURE(n);
    write_file_atomic(t.file("cut.pth"), std::string_view(bytes).substr(0, n));
    CHECK(load_error(t.file("cut.pth")).file == t.file("cut.pth"));
  }
  write_file_atomic(t.file("text.safetensors"), "hello, not a model");
  const Error e = load_error(t.file("text.safetensors"));
  CHECK(e.file == t.file("text.safetensors"));
  CHECK(std::string(e.what()).find(".pth") != std::string::npos);
  CHECK(load_error(t.file("does_not_exist.safetensors")).file == t.file("does_not_exist.safetensors"));
}

TEST_CASE("clone copies values into new parameter nodes") {
  const NeusModel a(ModelConfig::small(), 4);
  NeusModel b = a.clone();
  check_same_params(a, b);
  b.params().at("variance").node->value(0, 0) = 1.f;
  CHECK(a.params().at("variance").value()(0, 0) == 0.3f);
}

}  // namespace test_model_io
