#include <doctest/doctest.h>

#include <cstring>
#include <filesystem>

#include <mneu/core/parallel.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/optim/train.hpp>
#include "fixtures.hpp"

namespace test_train {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

optim::TrainOptions tiny(long iters, const std::string& ckpt) { return test::tiny_training(iters, ckpt, 3); }

std::vector<float> flat(const NeusModel& m) {
  std::vector<float> v;
  for (const auto& p : m.params().all()) v.insert(v.end(), p.value().data(), p.value().data() + p.value().size());
  return v;
}

}  // namespace

TEST_CASE("training resumed from its checkpoint ends bit-identical to the uninterrupted run") {
  const auto dir = std::filesystem::temp_directory_path() / "mneu_test_train";
  std::filesystem::create_directories(dir);
  const Dataset ds = make_scene_dataset(ProceduralScene(), 6, 16, 16, 1);
  const std::string a = (dir / "a.safetensors").string(), b = (dir / "b.safetensors").string();
  NeusModel m1(ModelConfig::small(), 0);
  optim::train(m1, ds, tiny(10, a));
  // The second run of the same 10 iterations stops after its checkpoint at 5, as if killed; a fresh
  // model then resumes from the files.
  NeusModel m2(ModelConfig::small(), 0);
  auto half = tiny(10, b);
  half.stop_after = 5;
  optim::train(m2, ds, half);
  NeusModel m3(ModelConfig::small(), 0);
  optim::train(m3, ds, tiny(10, b), {}, /*resume=*/true);
  const auto x = flat(m1), y = flat(m3);
  REQUIRE(x.size() == y.size());
  CHECK(std::memcmp(x.data(), y.data(), x.size() * sizeof(float)) == 0);
  CHECK(flat(m2) != x);  // the half-way model differs (the test would pass trivially otherwise)
  std::filesystem::remove_all(dir);
}

TEST_CASE("a training step lowers the colour loss on the built-in scene") {
  const Dataset ds = make_scene_dataset(ProceduralScene(), 6, 16, 16, 1);
  NeusModel m(ModelConfig::small(), 0);
  auto o = tiny(60, "");
  o.checkpoint_every = 0;
  o.batch_rays = 128;
  o.lr = 2e-3;
  std::vector<float> losses;
  optim::train(m, ds, o, [&](const optim::TrainProgress& p) { losses.push_back(p.color_loss); });
  REQUIRE(losses.size() == 60);
  float first = 0, last = 0;
  for (int i = 0; i < 10; ++i) first += losses[i], last += losses[50 + i];
  CHECK(last < 0.95f * first);  // measured: 0.91 after 60 iterations
}

TEST_CASE("training is bit-identical with 1 and 2 threads") {
  const Dataset ds = make_scene_dataset(ProceduralScene(), 4, 16, 16, 1);
  auto run = [&](int t) {
    ThreadScope scope(t);
    NeusModel m(ModelConfig::small(), 0);
    auto o = tiny(4, "");
    o.checkpoint_every = 0;
    optim::train(m, ds, o);
    return flat(m);
  };
  const auto a = run(1), b = run(2);
  CHECK(std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

namespace {
// The held-out views of `mneu bench train` (seed 0, 6 views): a 30-degree turntable at the training
// distance and fov, azimuths from 51 degrees, none a training view.
Dataset held_out_views(int size) {
  const SceneDatasetOptions so;
  return make_scene_dataset(ProceduralScene(), orbit_cameras(6, so.radius, 30.0, size, size, so.fov_x, 21.0 + 180.0 / 6), so);
}
}  // namespace

TEST_CASE("the shipped model of the built-in scene reaches 25 dB on held-out views (masked and full image)") {
  // Trained by the command in tests/data/models/README.md (8000 iterations of `mneu train builtin`).
  const NeusModel m = load_model(std::string(MNEU_TEST_DATA) + "/models/scene_small.safetensors");
  const Dataset eval = held_out_views(64);
  Dataset full = eval;
  full.masks.clear();
  RenderOptions ro;
  ro.n_samples = 32;
  ro.n_importance = 32;
  ro.up_sample_steps = 2;
  const double masked = optim::evaluate_psnr(m, eval, 1, 1000, ro), whole = optim::evaluate_psnr(m, full, 1, 1000, ro);
  MESSAGE("held-out PSNR: masked " << masked << " dB, full " << whole << " dB");
  CHECK(masked >= 25.0);  // bench train: 25.86
  CHECK(whole >= 25.0);   // bench train: 29.96
}

TEST_CASE("a short training run of the small preset raises held-out PSNR well above the initial model's") {
  // The CI-sized run (the 25 dB figure is the benchmark's, above): 400 iterations on 24 views of 24 x 24;
  // held-out masked PSNR rises slowly this early (bench train: 14.8 dB at 1000 iterations).
  const Dataset ds = make_scene_dataset(ProceduralScene(), 24, 24, 24, 1);
  const Dataset eval = held_out_views(24);
  NeusModel m(ModelConfig::small(), 0);
  RenderOptions ro;
  ro.n_samples = 16;
  ro.n_importance = 16;
  ro.up_sample_steps = 2;
  const double before = optim::evaluate_psnr(m, eval, 1, 1000, ro);
  auto o = tiny(400, "");
  o.checkpoint_every = 0;
  o.batch_rays = 128;
  o.lr = 4e-3;
  o.render = ro;
  optim::train(m, ds, o);
  const double after = optim::evaluate_psnr(m, eval, 1, 1000, ro);
  MESSAGE("held-out masked PSNR " << before << " -> " << after << " dB");
  CHECK(after > before + 1.0);  // measured: 11.91 -> 13.56
}

}  // namespace test_train
