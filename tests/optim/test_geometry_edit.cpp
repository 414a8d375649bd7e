#include <doctest/doctest.h>

#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/geometry_editor.hpp>

namespace test_geometry_edit {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {
// A sphere mesh of radius r, centre c, from an analytic SDF on a grid; with bump_r > 0, united with a
// sphere of that radius centred at bump.
Mesh sphere(float r, Eigen::Vector3f c, int n = 40, float bump_r = 0, Eigen::Vector3f bump = Eigen::Vector3f::Zero()) {
  const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  std::vector<float> v(static_cast<std::size_t>(g.num_nodes()));
  for (std::int64_t i = 0; i < g.num_nodes(); ++i) {
    v[std::size_t(i)] = (g.node(i) - c).norm() - r;
    if (bump_r > 0) v[std::size_t(i)] = std::min(v[std::size_t(i)], (g.node(i) - bump).norm() - bump_r);
  }
  const auto mt = marching_tets(g, v.data(), 0.f);
  Mesh m;
  m.V = mt.V;
  m.F = mt.F;
  return m;
}
}  // namespace

TEST_CASE("a geometry edit moves the field's surface to the target mesh (Chamfer cut at least 5x)") {
  // Source: the geometric-init surface (about a sphere of radius 0.5); target: a shifted, larger sphere.
  const Mesh source = sphere(0.45f, Eigen::Vector3f::Zero());
  const Mesh target = sphere(0.55f, Eigen::Vector3f(0.1f, 0.f, 0.f));
  optim::GeometryEditOptions o;
  o.depths = {5, 6};
  o.iters_per_depth = 40;
  o.lr = 3e-3;
  o.target_samples = 20000;
  o.eikonal_points = 1024;
  NeusModel model(ModelConfig::small(), 1);
  const Tensorf color_before = model.params().at("color.lin0.weight_v").value();
  const auto rep = optim::geometry_edit(model, source, target, o);  // incremental evaluation (the default)
  // The same edit evaluating every node at every step.
  NeusModel model_full(ModelConfig::small(), 1);
  optim::GeometryEditOptions of = o;
  of.refresh_every = 1;
  const auto full = optim::geometry_edit(model_full, source, target, of);
  const double frac = double(rep.nodes_evaluated) / double(rep.nodes_stepped);
  MESSAGE("mean Chamfer before " << rep.chamfer_before << " after " << rep.chamfer_after << " (" << 100 * frac
          << "% of node evaluations, " << rep.missed_sign_changes << " missed); every node every step: after "
          << full.chamfer_after);
  CHECK(rep.chamfer_after * 5 < rep.chamfer_before);  // measured: 79x
  CHECK(full.chamfer_after * 5 < full.chamfer_before);
  CHECK(rep.chamfer_after < 1.5 * full.chamfer_after);
  CHECK(frac < 0.8);
  CHECK(full.nodes_evaluated == full.nodes_stepped);
  CHECK(full.missed_sign_changes == 0);
  // The colour network is frozen.
  CHECK((model.params().at("color.lin0.weight_v").value().array() == color_before.array()).all());
}

TEST_CASE("incremental evaluation counts the sign changes its partial steps missed") {
  // The edit above at one depth, with the default band and with a zero band (only the last step's
  // crossing nodes are re-evaluated between full passes), which must miss many and say so.
  const Mesh source = sphere(0.45f, Eigen::Vector3f::Zero());
  const Mesh target = sphere(0.55f, Eigen::Vector3f(0.1f, 0.f, 0.f));
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.iters_per_depth = 30;  // full passes at steps 0, 10, 20
  o.lr = 3e-3;
  o.target_samples = 10000;
  o.eikonal_points = 512;
  o.preserve_points = 1024;
  auto run = [&](float band) {
    NeusModel model(ModelConfig::small(), 1);
    optim::GeometryEditOptions oo = o;
    oo.active_band = band;
    return optim::geometry_edit(model, source, target, oo);
  };
  const auto inc = run(3.f), blind = run(0.f);
  MESSAGE("missed sign changes: band 3 cells " << inc.missed_sign_changes << ", no band " << blind.missed_sign_changes);
  CHECK(blind.missed_sign_changes > 0);
  CHECK(inc.missed_sign_changes * 20 < blind.missed_sign_changes);
}

TEST_CASE("a diverging geometry edit stops with an error naming the blow-up") {
  // The field's own surface as the target (nothing to do).
  const Mesh source = sphere(0.5f, Eigen::Vector3f::Zero(), 24);
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.iters_per_depth = 20;
  o.target_samples = 5000;
  o.eikonal_points = 256;
  o.preserve_weight = 0;
  // A learning rate far too large: the surface is gone within a few steps.
  {
    NeusModel model(ModelConfig::small(), 1);
    o.lr = 0.05;
    CHECK_THROWS_WITH(optim::geometry_edit(model, source, source, o), doctest::Contains("diverging: the field lost its surface"));
  }
  // A sane one does not trip the default threshold (20 x the first step's Chamfer) ...
  o.lr = 1e-3;
  {
    NeusModel model(ModelConfig::small(), 1);
    CHECK_NOTHROW(optim::geometry_edit(model, source, source, o));
  }
  // ... and the rise check is live: a threshold of 0.1 x (the loss must fall tenfold within 5 steps) trips.
  {
    NeusModel model(ModelConfig::small(), 1);
    o.divergence_factor = 0.1f;
    CHECK_THROWS_WITH(optim::geometry_edit(model, source, source, o), doctest::Contains("diverging: the Chamfer loss rose"));
  }
}

TEST_CASE("a target outside the editable box is an error and the model is untouched") {
  NeusModel model(ModelConfig::small(), 1);
  const Tensorf before = model.params().at("sdf.lin0.weight_v").value();
  Mesh target = sphere(0.3f, Eigen::Vector3f::Zero());
  target.V.col(0).array() += 5.f;
  CHECK_THROWS_WITH(optim::geometry_edit(model, sphere(0.4f, Eigen::Vector3f::Zero()), target, {}),
                    doctest::Contains("outside the editable box"));
  CHECK((model.params().at("sdf.lin0.weight_v").value().array() == before.array()).all());
}

TEST_CASE("the preservation term holds the SDF network's output on the unedited surface, and the edit still lands") {
  // Source: the field's own surface (geometric init: about the sphere of radius 0.5); target: the same
  // with a bump at +x. Probe: the far side (x < -0.2) of the source surface, where nothing was edited.
  const Mesh source = sphere(0.5f, Eigen::Vector3f::Zero(), 32);
  const Mesh target = sphere(0.5f, Eigen::Vector3f::Zero(), 32, 0.15f, Eigen::Vector3f(0.5f, 0, 0));
  std::vector<Eigen::Index> far;
  for (Eigen::Index i = 0; i < source.V.rows(); ++i)
    if (source.V(i, 0) < -0.2f) far.push_back(i);
  REQUIRE(far.size() > 50);
  Tensorf probe(Eigen::Index(far.size()), 3);
  for (std::size_t i = 0; i < far.size(); ++i) probe.row(Eigen::Index(i)) = source.V.row(far[i]);
  double drift[2] = {0, 0}, ratio[2] = {0, 0};
  std::int64_t anchors = 0;
  for (int w = 0; w < 2; ++w) {
    NeusModel model(ModelConfig::small(), 1);
    const NeusModel original = model.clone();
    optim::GeometryEditOptions o;
    o.depths = {5, 6};
    o.iters_per_depth = 150;  // the held term slows the edit down (default weight: 4.5x cut at 80 per depth)
    o.lr = 3e-3;
    o.target_samples = 20000;
    o.eikonal_points = 1024;
    o.preserve_points = 1024;
    o.preserve_weight = w == 1 ? optim::GeometryEditOptions{}.preserve_weight : 0.f;
    const auto rep = optim::geometry_edit(model, source, target, o);
    ratio[w] = rep.chamfer_before / rep.chamfer_after;
    if (w == 1) anchors = rep.preserve_anchors;
    ad::NoGrad off;
    const auto a = model.sdf_forward(ad::constant(probe), false), b = original.sdf_forward(ad::constant(probe), false);
    drift[w] = (a.feature.value() - b.feature.value()).squaredNorm() / double(b.feature.value().size()) +
               (a.sdf.value() - b.sdf.value()).squaredNorm() / double(b.sdf.value().size());
  }
  MESSAGE("far-side output drift (mean squared, sdf + features): without " << drift[0] << ", with " << drift[1]
                                                                          << "; Chamfer cut " << ratio[0] << "x, "
                                                                          << ratio[1] << "x; anchors " << anchors);
  CHECK(anchors > 0);
  CHECK(anchors < source.V.rows());  // the bump's neighbourhood is left free
  CHECK(drift[1] < 0.25 * drift[0]);
  CHECK(ratio[1] > 5);
}

TEST_CASE("a dry geometry step changes nothing: the next step is the same step, with the same gradients") {
  const Mesh source = sphere(0.45f, Eigen::Vector3f::Zero(), 24);
  const Mesh target = sphere(0.5f, Eigen::Vector3f(0.05f, 0.f, 0.f), 24);
  NeusModel model(ModelConfig::small(), 1);
  const Tensorf w_before = model.params().at("sdf.lin0.weight_v").value();
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.target_samples = 5000;
  o.eikonal_points = 256;
  o.preserve_points = 256;
  optim::GeometryEditor editor(model, source, target, o);
  editor.set_depth(5);
  const optim::GeometryStep dry = editor.step(false);
  CHECK((model.params().at("sdf.lin0.weight_v").value().array() == w_before.array()).all());
  const optim::GeometryStep real = editor.step();
  CHECK(real.iter == dry.iter);
  CHECK(real.chamfer == dry.chamfer);
  CHECK(real.loss == dry.loss);
  CHECK((real.dV.array() == dry.dV.array()).all());
  REQUIRE(real.grads.size() == dry.grads.size());
  double g = 0;
  for (std::size_t k = 0; k < real.grads.size(); ++k) {
    CHECK((real.grads[k].array() == dry.grads[k].array()).all());
    g += real.grads[k].norm();
  }
  CHECK(g > 0);
  CHECK((model.params().at("sdf.lin0.weight_v").value().array() != w_before.array()).any());  // updated
  CHECK(editor.step().iter == 1);
}

}  // namespace test_geometry_edit
