#include <doctest/doctest.h>

#include <cmath>
#include <string>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/optim/geometry_edit.hpp>
#include <mneu/optim/geometry_editor.hpp>
#include "fixtures.hpp"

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

// The edit of the first tests: the geometric-init surface (about a sphere of radius 0.5) to a shifted,
// larger sphere, at depths 5 and 6 with 40 iterations each.
struct ShiftedSphere {
  Mesh source = sphere(0.45f, Eigen::Vector3f::Zero());
  Mesh target = sphere(0.55f, Eigen::Vector3f(0.1f, 0.f, 0.f));
  optim::GeometryEditOptions o;
  ShiftedSphere() {
    o.depths = {5, 6};
    o.iters_per_depth = 40;
    o.lr = 3e-3;
    o.target_samples = 20000;
    o.eikonal_points = 1024;
  }
};
}  // namespace

TEST_CASE("a geometry edit moves the field's surface to the target mesh (Chamfer cut at least 5x)") {
  const ShiftedSphere e;
  const Mesh &source = e.source, &target = e.target;
  const optim::GeometryEditOptions& o = e.o;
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

TEST_CASE("a backward on sampled crossing nodes (backprop_nodes) runs on its budget and cuts the Chamfer as much as the exact one") {
  // The edit above; the budget a quarter of the crossing edges' nodes of its first step at depth 6.
  ShiftedSphere e;
  const Mesh &source = e.source, &target = e.target;
  optim::GeometryEditOptions& o = e.o;
  std::int64_t crossing = 0;
  {
    NeusModel m(ModelConfig::small(), 1);
    optim::GeometryEditor ed(m, source, target, o);
    ed.set_depth(6);
    const optim::GeometryStep st = ed.step(false);
    crossing = st.backprop_nodes;  // every crossing node when the budget is 0
    optim::GeometryEditOptions ob = o;
    ob.backprop_nodes = crossing / 4;
    NeusModel mb(ModelConfig::small(), 1);
    optim::GeometryEditor eb(mb, source, target, ob);
    eb.set_depth(6);
    const optim::GeometryStep sb = eb.step(false);
    CHECK(std::abs(sb.backprop_nodes - crossing / 4) <= 1);
    // The same loss and mesh; only the gradient is an estimate (nonzero, and not the exact one).
    CHECK(sb.chamfer == st.chamfer);
    double dot = 0, n_exact = 0, n_est = 0;
    for (std::size_t k = 0; k < st.grads.size(); ++k) {
      dot += double((st.grads[k].array() * sb.grads[k].array()).sum());
      n_exact += double(st.grads[k].squaredNorm());
      n_est += double(sb.grads[k].squaredNorm());
    }
    const double cosine = dot / std::sqrt(n_exact * n_est);
    MESSAGE(crossing << " crossing nodes at depth 6; the gradient on a quarter of them: cosine " << cosine << " with the exact one");
    CHECK(cosine > 0.5);
    CHECK(cosine < 1);
  }
  o.backprop_nodes = crossing / 4;
  NeusModel sampled(ModelConfig::small(), 1), exact(ModelConfig::small(), 1);
  const auto rs = optim::geometry_edit(sampled, source, target, o);
  o.backprop_nodes = 0;
  const auto re = optim::geometry_edit(exact, source, target, o);
  MESSAGE("Chamfer " << re.chamfer_before << " -> " << re.chamfer_after << " exact, -> " << rs.chamfer_after
          << " with the backward on " << crossing / 4 << " nodes");
  CHECK(rs.chamfer_after * 5 < rs.chamfer_before);
  CHECK(rs.chamfer_after < 1.5 * re.chamfer_after);
}

TEST_CASE("incremental evaluation counts the sign changes its partial steps missed") {
  // The edit above at one depth with the motion guard off (full passes every 10 steps only) and the rise
  // check of the step control off, with the default band and with a zero band (only the last step's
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
  o.drift_fraction = 0;
  o.probes = 0;
  o.step_back_factor = 1e9f;
  o.node_schedule_per_node = false;  // the band's count (the per-node schedule: the test after next)
  auto run = [&](float band) {
    NeusModel model(ModelConfig::small(), 1);
    optim::GeometryEditOptions oo = o;
    oo.active_band = band;
    return optim::geometry_edit(model, source, target, oo);
  };
  const auto inc = run(3.f), blind = run(0.f);
  MESSAGE("missed sign changes: band 3 cells " << inc.missed_sign_changes << ", no band " << blind.missed_sign_changes);
  CHECK(blind.missed_sign_changes > 0);
  CHECK(inc.missed_sign_changes * 5 < blind.missed_sign_changes);  // measured: 503 and 6611
  CHECK(inc.full_passes == 3);
}

TEST_CASE("the motion guard turns a partial step into a full pass before a fast-moving field changes sign unseen") {
  // A young network: its whole surface moves in the first steps. With a band of one cell and
  // full passes every 10 steps only, partial steps miss sign changes; the guard (measured motion of the
  // re-evaluated nodes and of probes among the kept ones) catches them before the mesh is extracted.
  const Mesh source = sphere(0.45f, Eigen::Vector3f::Zero());
  const Mesh target = sphere(0.55f, Eigen::Vector3f(0.1f, 0.f, 0.f));
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.iters_per_depth = 30;
  o.lr = 3e-3;
  o.target_samples = 10000;
  o.eikonal_points = 512;
  o.preserve_points = 1024;
  o.active_band = 1.f;
  o.node_schedule_per_node = false;  // the band of one cell
  auto run = [&](bool guard) {
    NeusModel model(ModelConfig::small(), 1);
    optim::GeometryEditOptions oo = o;
    if (!guard) oo.drift_fraction = 0, oo.probes = 0;
    return optim::geometry_edit(model, source, target, oo);
  };
  const auto off = run(false), on = run(true);
  MESSAGE("missed sign changes: guard off " << off.missed_sign_changes << " (" << off.full_passes << " full passes), on "
          << on.missed_sign_changes << " (" << on.full_passes << " full passes, "
          << 100.0 * double(on.nodes_evaluated) / double(on.nodes_stepped) << "% of node evaluations)");
  CHECK(off.missed_sign_changes > 0);
  CHECK(on.missed_sign_changes == 0);
  CHECK(on.full_passes > off.full_passes);
  CHECK(on.nodes_evaluated < on.nodes_stepped);  // still incremental between the full passes it needs
}

TEST_CASE("the per-node schedule evaluates fewer nodes than the band, misses no sign change and cuts the Chamfer as much; a fast edit ends as close") {
  // The first test's edit (a young network: its whole surface moves) at two depths, and a fast one: a
  // shifted sphere at lr 1e-2 where most passes are full ones either way. The fast edit is chaotic:
  // last-bit changes of the network's arithmetic (its sdf-only tape, 2026-12-25) moved one run's end
  // from 0.0033 to 0.0094 with the band and from 0.0027 to 0.013 per node, so it is compared over eight
  // networks (geometric means), not one. Before the per-node schedule took the band's nodes right after
  // a full pass the guard called for, it missed 46 sign changes on three of these eight networks (1, 11,
  // 34) and ended one 6x further than the band; the band itself misses 33 on network 8. Without the
  // guard it ended such an edit 16x further from the target (7.4e-4 against 4.6e-5, another seed).
  const Mesh source = sphere(0.45f, Eigen::Vector3f::Zero());
  struct Case {
    const char* name;
    Mesh target;
    double lr;
    bool fewer;  // a moving, not racing field: fewer node evaluations than the band
    std::vector<std::uint64_t> seeds;
  };
  const Case cases[] = {{"larger, shifted sphere, lr 3e-3", sphere(0.55f, Eigen::Vector3f(0.1f, 0.f, 0.f)), 3e-3, true, {1}},
                        {"sphere shifted up, lr 1e-2", sphere(0.5f, Eigen::Vector3f(0.f, 0.15f, 0.f)), 1e-2, false, {1, 2, 3, 4, 5, 6, 7, 8}}};
  for (const Case& c : cases) {
    const std::string name = c.name;
    CAPTURE(name);
    optim::GeometryEditOptions o;
    o.depths = {5, 6};
    o.iters_per_depth = 40;
    o.lr = c.lr;
    o.target_samples = 20000;
    o.eikonal_points = 1024;
    auto run = [&](bool per_node, std::uint64_t seed) {
      NeusModel model(ModelConfig::small(), seed);
      optim::GeometryEditOptions oo = o;
      oo.node_schedule_per_node = per_node;
      return optim::geometry_edit(model, source, c.target, oo);
    };
    auto frac = [](const optim::GeometryEditReport& r) { return double(r.nodes_evaluated) / double(r.nodes_stepped); };
    double log_band = 0, log_node = 0, log_cut = 0;  // sums over the seeds
    for (const std::uint64_t seed : c.seeds) {
      const auto band = run(false, seed), node = run(true, seed);
      MESSAGE(name << ", network seed " << seed << ": band " << 100 * frac(band) << "% of node evaluations, "
              << band.full_passes << " full passes, " << band.missed_sign_changes << " missed, Chamfer "
              << band.chamfer_before << " -> " << band.chamfer_after << "; per node " << 100 * frac(node) << "%, "
              << node.full_passes << " full passes, " << node.missed_sign_changes << " missed, Chamfer -> "
              << node.chamfer_after);
      if (c.fewer) CHECK(frac(node) < 0.9 * frac(band));  // measured: 58 % against 68 %
      CHECK(node.missed_sign_changes == 0);
      log_band += std::log(band.chamfer_after);
      log_node += std::log(node.chamfer_after);
      log_cut += std::log(node.chamfer_before / node.chamfer_after);
    }
    const double n = double(c.seeds.size());
    const double ratio = std::exp((log_node - log_band) / n), cut = std::exp(log_cut / n);
    MESSAGE(name << ": per node / band, Chamfer after (geometric mean) " << ratio << "; per node's cut " << cut << "x");
    CHECK(ratio < 1.5);
    CHECK(cut > 3);  // measured: 5.8x (the band's 5.5x)
  }
}

TEST_CASE("a geometry edit with a step far too large steps back, lowers the step and finishes") {
  // The field's own surface as the target (nothing to do), at a learning rate that wrecks the surface
  // within a few steps: the step control goes back to the last healthy state with a smaller rate, each
  // time, and the edit ends near where it started.
  const Mesh source = sphere(0.5f, Eigen::Vector3f::Zero(), 24);
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.iters_per_depth = 20;
  o.target_samples = 5000;
  o.eikonal_points = 256;
  o.preserve_weight = 0;
  o.lr = 0.05;
  NeusModel model(ModelConfig::small(), 1);
  std::vector<std::string> events;
  const auto rep = optim::geometry_edit(model, source, source, o, [&](const optim::GeometryEditProgress& p) {
    if (!p.event.empty()) events.push_back(p.event);
  });
  MESSAGE(rep.step_backs.size() << " step backs, lr " << o.lr << " -> " << rep.lr_final << "; Chamfer " << rep.chamfer_before
                                << " -> " << rep.chamfer_after);
  REQUIRE(!rep.step_backs.empty());
  CHECK(events.size() == rep.step_backs.size());
  CHECK(events[0].find("step control") != std::string::npos);
  CHECK(rep.lr_final < o.lr);
  CHECK(rep.lr_final == doctest::Approx(o.lr * std::pow(o.lr_factor, double(rep.step_backs.size()))));
  CHECK(rep.steps > o.iters_per_depth);  // the steps undone were done again
  for (const auto& b : rep.step_backs) CHECK(b.back_to <= b.iter);
  CHECK(rep.chamfer_after < 3 * rep.chamfer_before + 1e-4);
  // A sane step never steps back.
  NeusModel m2(ModelConfig::small(), 1);
  o.lr = 1e-3;
  const auto sane = optim::geometry_edit(m2, source, source, o);
  CHECK(sane.step_backs.empty());
  CHECK(sane.lr_final == o.lr);
}

TEST_CASE("a geometry edit that cannot recover stops with an error after its step backs") {
  const Mesh source = sphere(0.5f, Eigen::Vector3f::Zero(), 24);
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.iters_per_depth = 5;
  o.target_samples = 2000;
  o.eikonal_points = 128;
  o.preserve_weight = 0;
  o.max_step_backs = 2;
  // A step so large that two step backs (lr x 0.09) leave it far too large.
  {
    NeusModel model(ModelConfig::small(), 1);
    optim::GeometryEditOptions oo = o;
    oo.lr = 1e3;
    oo.iters_per_depth = 20;
    CHECK_THROWS_WITH(optim::geometry_edit(model, source, source, oo), doctest::Contains("after 2 step backs"));
  }
  // A network with a NaN gives no surface to start from: an Error at once.
  {
    NeusModel model(ModelConfig::small(), 1);
    ad::Var<float> w = model.params().at("sdf.lin1.bias");
    w.mutable_value()(0, 3) = NAN;
    CHECK_THROWS_WITH(optim::geometry_edit(model, source, source, o), doctest::Contains("no surface"));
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
  optim::GeometryEditOptions o;
  o.depths = {5};
  o.target_samples = 5000;
  o.eikonal_points = 256;
  o.preserve_points = 256;
  optim::GeometryEditor editor(model, source, target, o);
  editor.set_depth(5);
  const auto steps = test::dry_then_real_step(editor, model, "sdf.lin0.weight_v");
  const optim::GeometryStep &dry = steps.dry, &real = steps.real;
  CHECK(real.chamfer == dry.chamfer);
  CHECK((real.dV.array() == dry.dV.array()).all());
  CHECK(editor.step().iter == 1);
}

}  // namespace test_geometry_edit
