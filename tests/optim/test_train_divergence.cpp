// The training loop's watch on its loss (optim/train.cpp): a NaN loss or a blow-up stops the run with a
// report, and the checkpoint on disk stays the last good one (never the bad model).
#include <doctest/doctest.h>

#include <filesystem>
#include <limits>

#include <mneu/autodiff/numerics.hpp>
#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/optim/train.hpp>
#include "fixtures.hpp"

namespace test_train_divergence {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

optim::TrainOptions tiny(long iters, const std::string& ckpt) { return test::tiny_training(iters, ckpt, 5); }

std::filesystem::path fresh_dir(const char* name) {
  const auto d = std::filesystem::temp_directory_path() / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("a poisoned parameter stops training with a report and leaves the previous checkpoint's bytes intact") {
  const auto dir = fresh_dir("mneu_test_train_nan");
  const std::string ck = (dir / "m.safetensors").string();
  const Dataset ds = make_scene_dataset(ProceduralScene(), 4, 16, 16, 1);
  NeusModel good(ModelConfig::small(), 0);
  optim::train(good, ds, tiny(5, ck));
  const std::string model_before = read_file(ck), adam_before = read_file(ck + ".adam");

  NeusModel bad(ModelConfig::small(), 0);
  bad.params().at("sdf.lin0.bias").node->value(0, 3) = std::numeric_limits<float>::quiet_NaN();
  const std::string msg = error_of([&] { optim::train(bad, ds, tiny(10, ck)); });
  CHECK(msg.find("stopped at iteration 0") != std::string::npos);
  CHECK(msg.find("the loss is NaN") != std::string::npos);
  CHECK(msg.find("sdf.lin0.bias") != std::string::npos);  // the poisoned tensor is named
  CHECK(msg.find("--check-numerics") != std::string::npos);
  CHECK(read_file(ck) == model_before);
  CHECK(read_file(ck + ".adam") == adam_before);

  SUBCASE("with --check-numerics the first op producing NaN is named") {
    ad::CheckNumerics on;
    const std::string m2 = error_of([&] { optim::train(bad, ds, tiny(10, ck)); });
    CHECK(m2.find("stopped at iteration 0: op '") != std::string::npos);
    CHECK(m2.find("sdf.lin0.bias") != std::string::npos);
    CHECK(read_file(ck) == model_before);
  }
  std::filesystem::remove_all(dir);
}

TEST_CASE("a loss blow-up stops training and keeps the last good checkpoint") {
  const auto dir = fresh_dir("mneu_test_train_blowup");
  const std::string ck = (dir / "m.safetensors").string();
  const Dataset ds = make_scene_dataset(ProceduralScene(), 4, 16, 16, 1);
  NeusModel m(ModelConfig::small(), 0);
  std::string at20;
  const std::string msg = error_of([&] {
    optim::train(m, ds, tiny(40, ck), [&](const optim::TrainProgress& p) {
      if (p.iter == 21) at20 = read_file(ck);  // the checkpoint written after iteration 20
      if (p.iter == 22)                          // sabotage: the SDF's last layer scaled 1e3 (Eikonal ~1e6)
        for (auto& v : m.params().with_prefix("sdf.lin4.weight_g")) v.node->value *= 1e3f;
    });
  });
  INFO(msg);
  CHECK(msg.find("stopped at iteration 22") != std::string::npos);
  CHECK(msg.find("diverged") != std::string::npos);
  CHECK(msg.find("kept the last good checkpoint") != std::string::npos);
  CHECK(msg.find("(iteration 20)") != std::string::npos);
  REQUIRE_FALSE(at20.empty());
  CHECK(read_file(ck) == at20);
  std::filesystem::remove_all(dir);
}

}  // namespace test_train_divergence
