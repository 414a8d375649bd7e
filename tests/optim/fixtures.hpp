#pragma once
// The optim suite's shared fixtures: a model's coloured surface mesh, the check of an editor's dry step,
// a tiny training run's options.
#include <doctest/doctest.h>

#include <cstdint>
#include <string>
#include <vector>

#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/optim/train.hpp>

namespace mneu::test {

// A model's surface mesh: marching tetrahedra on a res^3 grid over [-1, 1]^3 (extract/extract.hpp:
// grid_surface), coloured by colour extraction from `cams` with `ro`.
inline Mesh coloured_grid_mesh(const NeusModel& model, int res, const std::vector<Camera>& cams, const RenderOptions& ro) {
  Mesh m = grid_surface(model, res);
  m.C = colour_extraction(model, m.V, vertex_normals(m), cams, {.render = ro}).C;
  return m;
}

// A training run of a few rays and samples per step (CI-sized), checkpointing every 5 iterations to
// `ckpt` (empty: none).
inline optim::TrainOptions tiny_training(long iters, const std::string& ckpt, std::uint64_t seed) {
  optim::TrainOptions o;
  o.iters = iters;
  o.batch_rays = 32;
  o.render.n_samples = 8;
  o.render.n_importance = 8;
  o.render.up_sample_steps = 2;
  o.seed = seed;
  o.checkpoint_every = 5;
  o.checkpoint_path = ckpt;
  return o;
}

// An editor's dry step (optim/geometry_editor.hpp, colour_editor.hpp): a step with update = false
// leaves the network as it was, and the real step after it gives the same iteration, loss and gradients
// (not all zero) and moves the network. Returns both steps for each editor's own comparisons.
template <class Step>
struct DryAndReal {
  Step dry, real;
};

// `param`: a parameter of the network the editor trains.
template <class Editor>
auto dry_then_real_step(Editor& editor, const NeusModel& model, const std::string& param) {
  const Tensorf before = model.params().at(param).value();
  DryAndReal<decltype(editor.step(false))> s{editor.step(false), {}};
  CHECK((model.params().at(param).value().array() == before.array()).all());
  s.real = editor.step();
  CHECK(s.real.iter == s.dry.iter);
  CHECK(s.real.loss == s.dry.loss);
  REQUIRE(s.real.grads.size() == s.dry.grads.size());
  double g = 0;
  for (std::size_t k = 0; k < s.real.grads.size(); ++k) {
    CHECK((s.real.grads[k].array() == s.dry.grads[k].array()).all());
    g += s.real.grads[k].norm();
  }
  CHECK(g > 0);
  CHECK((model.params().at(param).value().array() != before.array()).any());  // updated
  return s;
}

}  // namespace mneu::test
