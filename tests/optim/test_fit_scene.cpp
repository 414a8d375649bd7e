#include <doctest/doctest.h>

#include <mneu/optim/fit_scene.hpp>

namespace test_fit_scene {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

TEST_CASE("fitting a model to the built-in scene's exact SDF and albedo lowers both errors") {
  optim::FitSceneOptions o;
  o.sdf_batch = 1024;
  o.color_batch = 1024;
  o.sdf_iters = o.color_iters = 0;
  NeusModel init(ModelConfig::small(), 3);
  const auto before = optim::fit_scene(init, ProceduralScene(), o);  // no steps: the init's errors
  o.sdf_iters = 200;
  o.color_iters = 150;
  o.sdf_lr = 2e-3;
  o.color_lr = 3e-3;
  NeusModel m(ModelConfig::small(), 3);
  const Tensorf sdf_w = m.params().at("sdf.lin0.weight_v").value();
  const auto after = optim::fit_scene(m, ProceduralScene(), o);
  MESSAGE("SDF error near the surface " << before.sdf_mae_near << " -> " << after.sdf_mae_near << ", in the cube "
          << before.sdf_mae_uniform << " -> " << after.sdf_mae_uniform << "; colour error " << before.color_mae << " -> "
          << after.color_mae);
  CHECK(after.sdf_mae_near < 0.5 * before.sdf_mae_near);
  CHECK(after.sdf_mae_uniform < before.sdf_mae_uniform);
  CHECK(after.color_mae < 0.6 * before.color_mae);
  CHECK(std::abs(m.inv_s() - o.inv_s) < 1e-3 * o.inv_s);
  CHECK((m.params().at("sdf.lin0.weight_v").value().array() != sdf_w.array()).any());
  // Every parameter requires gradients again afterwards (the stages' freezing is scoped).
  for (const auto& p : m.params().all()) CHECK(p.requires_grad());
}

TEST_CASE("fit_scene rejects bad options") {
  NeusModel m(ModelConfig::small(), 3);
  optim::FitSceneOptions o;
  o.sdf_batch = 0;
  CHECK_THROWS_WITH(optim::fit_scene(m, ProceduralScene(), o), doctest::Contains("batches"));
  o = {};
  o.inv_s = -1;
  CHECK_THROWS_WITH(optim::fit_scene(m, ProceduralScene(), o), doctest::Contains("inv_s"));
}

}  // namespace test_fit_scene
