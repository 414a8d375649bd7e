// tests/field/test_train_render.cpp: the training render's fast sampler (field/train_render.cpp) against
// its exact one: nothing dropped gives exact's result, and with the default thresholds the colours and
// the gradient of a colour loss stay close while most samples leave the tape on a sharp field.
//
// Models: the fixture checkpoint (tests/data/neus: a NeuS with a background NeRF; its own variance,
// inv_s 22, and raised to inv_s 2000) and the demo's trained small model (no background).
#include <doctest/doctest.h>

#include <cmath>
#include <vector>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include "neus_fixture.hpp"

namespace test_train_render {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Index;

namespace {

using neus_fixture::fixture;
using neus_fixture::scene_small;

// A training-like batch: rays of two views, many on the object, some past it.
Tensorf batch_rays() {
  const RayBatch a = camera_rays(look_at({1.9, -1.2, 1.1}, {0, 0, 0}, {0, 0, 1}, 10, 10, 0.7));
  const RayBatch b = camera_rays(look_at({-0.6, 2.2, -0.9}, {0.05, 0, 0.05}, {0, 0, 1}, 8, 8, 0.5));
  Tensorf r(a.rows() + b.rows(), 6);
  r.topRows(a.rows()) = a;
  r.bottomRows(b.rows()) = b;
  return r;
}

RenderOptions train_opts(Sampler s) {
  RenderOptions ro;
  ro.sampler = s;
  ro.perturb = true;           // as training renders
  ro.cos_anneal_ratio = 0.5f;  // mid-anneal: both branches of the cosine term
  return ro;
}

// The render and, for a fixed linear functional of its colours and weight sums plus the Eikonal term,
// every parameter's gradient in one vector.
struct Taped {
  TrainRender tr;
  Eigen::VectorXd grad;
};
Taped taped(NeusModel& m, const Tensorf& rays, const RenderOptions& ro, float eikonal_weight) {
  Taped t;
  t.tr = render_rays_train(m, rays, ro, 11);
  Tensorf G(rays.rows(), 3);
  for (Index i = 0; i < G.rows(); ++i) G.row(i) << 1.f, -0.5f, 0.25f + 0.01f * float(i % 7);
  m.params().zero_grad();
  ad::backward(ad::sum(ad::mul(t.tr.rgb, ad::constant(G))) + ad::sum(t.tr.weight_sum) +
               ad::scale(t.tr.eikonal, eikonal_weight));
  std::vector<double> g;
  for (const ad::Var<float>& p : m.params().all()) {
    const Tensorf v = p.grad().defined() ? p.grad().value() : Tensorf(Tensorf::Zero(p.value().rows(), p.value().cols()));
    for (Index i = 0; i < v.size(); ++i) g.push_back(double(v.data()[i]));
  }
  t.grad = Eigen::Map<Eigen::VectorXd>(g.data(), Index(g.size()));
  return t;
}

}  // namespace

TEST_CASE("fast training render with nothing dropped (termination and budget 0) is the exact one") {
  struct C {
    std::string name;
    NeusModel m;
    bool background;
  };
  std::vector<C> cases;
  cases.push_back({"scene_small (no background)", scene_small(), false});
  cases.push_back({"fixture (background NeRF)", fixture(), true});
  const Tensorf rays = batch_rays();
  for (C& c : cases) {
    CAPTURE(c.name);
    RenderOptions ro = train_opts(Sampler::fast);
    ro.termination = 0.f;
    ro.refine_budget = 0.f;
    const Taped f = taped(c.m, rays, ro, c.background ? 0.f : 0.1f);
    const Taped e = taped(c.m, rays, train_opts(Sampler::exact), c.background ? 0.f : 0.1f);
    if (!c.background) CHECK(f.tr.taped_sdf == e.tr.taped_sdf);
    CHECK((f.tr.rgb.value() - e.tr.rgb.value()).cwiseAbs().maxCoeff() <= 1e-6f);
    CHECK((f.tr.weight_sum.value() - e.tr.weight_sum.value()).cwiseAbs().maxCoeff() <= 1e-6f);
    const double rel = (f.grad - e.grad).norm() / e.grad.norm();
    MESSAGE(c.name << ": relative gradient difference " << rel);
    CHECK(e.grad.norm() > 0);
    CHECK(rel <= 1e-5);
    // Without a background the Eikonal term is over the same samples; with one, the shell 1 <= |x| < 1.2
    // is rendered by the background and not on the SDF tape.
    if (!c.background) CHECK(std::abs(f.tr.eikonal.item() - e.tr.eikonal.item()) <= 1e-6f * e.tr.eikonal.item());
  }
}

TEST_CASE("fast training render, default thresholds: close colours and gradient, and a sharp field tapes few samples") {
  struct C {
    std::string name;
    NeusModel m;
    double max_taped_fraction;
  };
  std::vector<C> cases;
  cases.push_back({"fixture soft (inv_s 22)", fixture(), 1.0});
  cases.push_back({"fixture sharp (inv_s 2000)", fixture(2000), 0.2});
  cases.push_back({"scene_small (trained)", scene_small(), 0.5});
  const Tensorf rays = batch_rays();
  for (C& c : cases) {
    CAPTURE(c.name);
    const Taped f = taped(c.m, rays, train_opts(Sampler::fast), 0.f);
    const Taped e = taped(c.m, rays, train_opts(Sampler::exact), 0.f);
    const Tensorf d = (f.tr.rgb.value() - e.tr.rgb.value()).cwiseAbs();
    const double frac = double(f.tr.taped_sdf) / double(e.tr.taped_sdf);
    const double cosine = f.grad.dot(e.grad) / (f.grad.norm() * e.grad.norm());
    MESSAGE(c.name << ": taped SDF samples " << f.tr.taped_sdf << " of " << e.tr.taped_sdf << ", colour |fast - exact| mean "
                   << d.mean() << " max " << d.maxCoeff() << ", gradient cosine " << cosine);
    CHECK(frac <= c.max_taped_fraction);
    CHECK(d.mean() <= 1e-3f);
    CHECK(d.maxCoeff() <= 5e-3f);
    CHECK(cosine >= 0.995);
  }
}

}  // namespace test_train_render
