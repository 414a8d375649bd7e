#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <map>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_extract {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

// L = sum_v c_v . V_v for fixed pseudo-random c.
double vertex_loss(const MarchingTetsResult& r, Tensorf* dL_dV) {
  double L = 0;
  if (dL_dV) dL_dV->resize(r.V.rows(), 3);
  for (Eigen::Index i = 0; i < r.V.rows(); ++i)
    for (int c = 0; c < 3; ++c) {
      const float w = std::sin(float(i) * 0.37f + float(c) * 1.3f);
      L += double(w) * r.V(i, c);
      if (dL_dV) (*dL_dV)(i, c) = w;
    }
  return L;
}

}  // namespace

TEST_CASE("a geometric-init SDF network extracts as a closed, outward-oriented sphere-like surface") {
  NeusModel model(ModelConfig::small(), 3);
  const RegularGrid g = make_grid(48, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const auto values = evaluate_grid(model, g);
  const auto r = marching_tets(g, values.data(), 0.f);
  const auto t = topology_report(r.V, r.F);
  CHECK(t.watertight);
  CHECK(t.consistently_oriented);
  CHECK(t.euler == 2);
  CHECK(t.duplicate_vertices == 0);
  CHECK(t.zero_area_faces == 0);
  CHECK(signed_volume(r.V, r.F) > 0);
  // Vertices lie on the network's zero level set up to the linear-interpolation error, |sdf| < h / 4.
  const float h = 2.f / 47.f;
  const auto sv = model.sdf_infer(r.V, false, false);
  CHECK(sv.sdf.cwiseAbs().maxCoeff() < h / 4);
}

TEST_CASE("vertex-position gradients reach SDF parameters and match finite differences of the extraction") {
  NeusModel model(ModelConfig::small(), 5);
  const RegularGrid g = make_grid(24, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  auto values = evaluate_grid(model, g);
  const auto r = marching_tets(g, values.data(), 0.f);
  Tensorf dL_dV;
  vertex_loss(r, &dL_dV);
  const SparseNodeGrad ng = marching_tets_backward(g, values.data(), 0.f, r, dL_dV);
  model.params().zero_grad();
  backprop_nodes(model, ng, [&](std::int64_t i) { return g.node(i); });
  // Finite differences on a few parameters (central, in float; the topology must not change).
  struct Probe { std::string name; Eigen::Index i, j; };
  const int last = model.config().sdf.n_layers;
  const std::vector<Probe> probes{{"sdf.lin" + std::to_string(last) + ".bias", 0, 0},
                                  {"sdf.lin0.weight_v", 3, 1},
                                  {"sdf.lin1.weight_g", 5, 0}};
  for (const auto& p : probes) {
    auto v = model.params().at(p.name);
    REQUIRE(v.grad().defined());
    const double analytic = v.grad().value()(p.i, p.j);
    const float x0 = v.value()(p.i, p.j), eps = 2e-3f;
    // The mesh as a function of the parameters with its topology held fixed: the same crossing edges,
    // vertices re-interpolated from the new node values (eq. vertex_position, unclamped as in backward).
    auto L_at = [&](float x) {
      v.mutable_value()(p.i, p.j) = x;
      const auto vals = evaluate_grid(model, g);
      MarchingTetsResult rr = r;
      for (Eigen::Index k = 0; k < r.V.rows(); ++k) {
        const double sa = vals[std::size_t(r.edge(k, 0))], sb = vals[std::size_t(r.edge(k, 1))];
        const Eigen::Vector3d va = g.node(r.edge(k, 0)).cast<double>(), vb = g.node(r.edge(k, 1)).cast<double>();
        rr.V.row(k) = ((va * sb - vb * sa) / (sb - sa)).cast<float>().transpose();
      }
      return vertex_loss(rr, nullptr);
    };
    const double numeric = (L_at(x0 + eps) - L_at(x0 - eps)) / (2 * eps);
    v.mutable_value()(p.i, p.j) = x0;
    INFO(p.name << " analytic " << analytic << " numeric " << numeric);
    CHECK(std::abs(analytic - numeric) <= 0.02 * std::abs(numeric) + 1e-2);
  }
}

TEST_CASE("sample_node_grad keeps its budget, the largest gradients for certain and no zero one, and is unbiased") {
  // 2000 nodes: every 7th gradient zero, eight of +-100, the rest spread over [-1, 1].
  SparseNodeGrad g;
  for (int i = 0; i < 2000; ++i) {
    g.node.push_back(3 * i + 1);
    const float v = i % 7 == 0 ? 0.f : (i % 200 == 3 ? 100.f * (i % 400 == 3 ? 1.f : -1.f) : std::sin(1.7f * float(i)));
    g.grad.push_back(v);
  }
  const std::int64_t budget = 300;
  const int n_large = int(std::count_if(g.grad.begin(), g.grad.end(), [](float v) { return std::abs(v) == 100.f; }));
  REQUIRE(n_large == 8);
  std::map<std::int64_t, double> exact;
  for (std::size_t i = 0; i < g.node.size(); ++i) exact[g.node[i]] = g.grad[i];
  // The sum the backward computes, projected: sum_n w_n g_n for fixed weights w.
  auto w = [](std::int64_t n) { return std::cos(0.3 * double(n)); };
  double target = 0;
  for (const auto& [n, v] : exact) target += w(n) * v;
  const int draws = 4000;
  std::map<std::int64_t, double> mean;
  double proj = 0, proj2 = 0;
  for (int d = 0; d < draws; ++d) {
    Random rng(7, 1, std::uint64_t(d));
    const SparseNodeGrad s = sample_node_grad(g, budget, rng);
    REQUIRE(std::abs(std::int64_t(s.node.size()) - budget) <= 1);
    double p = 0;
    int large = 0;
    for (std::size_t i = 0; i < s.node.size(); ++i) {
      const double v = exact.at(s.node[i]);
      REQUIRE(v != 0);                          // a zero gradient is never drawn
      REQUIRE((s.grad[i] > 0) == (v > 0));      // reweighted, not flipped
      REQUIRE(std::abs(s.grad[i]) >= std::abs(v) * (1 - 1e-6));  // g / p with p <= 1
      if (std::abs(v) == 100) large += (s.grad[i] == float(v));  // p = 1: kept as it is
      mean[s.node[i]] += s.grad[i] / draws;
      p += w(s.node[i]) * s.grad[i];
    }
    REQUIRE(large == n_large);
    proj += p / draws;
    proj2 += p * p / draws;
  }
  // The projection's mean is the exact sum within 4 standard errors, and so is every node's mean.
  const double se = std::sqrt((proj2 - proj * proj) / draws);
  MESSAGE("projected gradient: exact " << target << ", mean of " << draws << " draws " << proj << " (standard error " << se << ")");
  CHECK(std::abs(proj - target) < 4 * se);
  double worst = 0;
  for (const auto& [n, v] : exact) {
    if (std::abs(v) < 0.5 || std::abs(v) == 100) continue;
    // Per node: g / p with probability p, else 0; p = c |g| with c about 0.27 here, so p >= 0.13 and the
    // relative standard error of the mean is at most sqrt((1 / p - 1) / draws) = 0.04.
    const double m = mean.count(n) ? mean.at(n) : 0.0;
    worst = std::max(worst, std::abs(m - v) / std::abs(v));
  }
  MESSAGE("worst relative error of a node's mean gradient over the draws (|g| >= 0.5): " << worst);
  CHECK(worst < 0.25);
  // A budget that covers every nonzero gradient gives g back; a budget below 1 is an error.
  Random rng(7, 2);
  const SparseNodeGrad all = sample_node_grad(g, 2000, rng);
  CHECK(all.node == g.node);
  CHECK(all.grad == g.grad);
  CHECK_THROWS_AS(sample_node_grad(g, 0, rng), Error);
}

TEST_CASE("banded grid evaluation gives the same mesh as the full grid while evaluating fewer nodes") {
  NeusModel model(ModelConfig::small(), 7);
  const RegularGrid g = make_grid(65, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const auto full = evaluate_grid(model, g);
  BandStats st;
  const auto band = evaluate_grid_banded(model, g, 4, 1.5f, &st);
  const auto a = marching_tets(g, full.data(), 0.f), b = marching_tets(g, band.data(), 0.f);
  REQUIRE(a.V.rows() == b.V.rows());
  REQUIRE(a.F.rows() == b.F.rows());
  CHECK((a.V.array() == b.V.array()).all());
  CHECK((a.F.array() == b.F.array()).all());
  const std::int64_t evaluated = st.coarse_nodes + st.fine_evaluated;
  MESSAGE("banded evaluation: " << evaluated << " of " << st.total_nodes << " nodes");
  CHECK(evaluated < st.total_nodes / 2);
}

}  // namespace test_extract
