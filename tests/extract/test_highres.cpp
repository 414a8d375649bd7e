#include <doctest/doctest.h>

#include <cmath>

#include <mneu/core/parallel.hpp>
#include <mneu/field/model.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/extract/highres.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_highres {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {
// An off-centre torus and a sphere: surfaces crossing many slab and cell faces, two components.
float shape(const Eigen::Vector3f& p) {
  const Eigen::Vector3f q = p - Eigen::Vector3f(0.1f, -0.05f, 0.07f);
  const float ring = std::sqrt(q.x() * q.x() + q.y() * q.y()) - 0.5f;
  const float torus = std::sqrt(ring * ring + q.z() * q.z()) - 0.18f;
  const float ball = (p - Eigen::Vector3f(-0.45f, 0.5f, -0.4f)).norm() - 0.23f;
  return std::min(torus, ball);
}
const SdfBatchFn analytic = [](const Tensorf& pts, float* out) {
  for (Eigen::Index i = 0; i < pts.rows(); ++i) out[i] = shape(pts.row(i).transpose());
};

void check_identical(const MarchingTetsResult& a, const MarchingTetsResult& b) {
  REQUIRE(a.V.rows() == b.V.rows());
  REQUIRE(a.F.rows() == b.F.rows());
  CHECK((a.V.array() == b.V.array()).all());
  CHECK((a.F.array() == b.F.array()).all());
  CHECK((a.edge.array() == b.edge.array()).all());
  CHECK((a.w.array() == b.w.array()).all());
}
}  // namespace

TEST_CASE("high-resolution extraction equals the full-grid extraction exactly and is watertight") {
  for (int n : {96, 91}) {  // 91: the last coarse cell is thinner than the others
    INFO("n = " << n);
    const RegularGrid g = make_grid(n, Eigen::Vector3f(-1.f, -1.f, -0.9f), Eigen::Vector3f(1.f, 1.1f, 1.f));
    std::vector<float> full(std::size_t(g.num_nodes()));
    for (std::int64_t i = 0; i < g.num_nodes(); ++i) full[std::size_t(i)] = shape(g.node(i));
    const MarchingTetsResult ref = marching_tets(g, full.data(), 0.f);
    HighresOptions o;
    o.coarse_step = 8;
    HighresStats st;
    const MarchingTetsResult hr = extract_highres(analytic, g, o, &st);
    check_identical(hr, ref);
    const TopologyReport t = topology_report(hr.V, hr.F);
    CHECK(t.watertight);
    CHECK(t.duplicate_vertices == 0);
    CHECK(t.components == 2);
    CHECK(t.euler == 0 + 2);  // torus (0) + sphere (2)
    CHECK(st.slabs == (n - 2) / 8 + 1);
    MESSAGE("n " << n << ": " << st.coarse_nodes + st.fine_evaluated << " of " << g.num_nodes()
                 << " nodes evaluated, " << st.active_cells << " of " << st.cells << " cells active");
    CHECK(st.coarse_nodes + st.fine_evaluated < g.num_nodes());
  }
}

TEST_CASE("high-resolution extraction evaluates the band only: its share of nodes shrinks as resolution grows") {
  double share[2];
  int t = 0;
  for (int n : {96, 192}) {
    const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
    HighresStats st;
    extract_highres(analytic, g, {}, &st);  // default step 4
    share[t++] = double(st.coarse_nodes + st.fine_evaluated) / double(g.num_nodes());
    MESSAGE("n " << n << ": " << st.coarse_nodes + st.fine_evaluated << " of " << g.num_nodes() << " nodes evaluated");
  }
  CHECK(share[0] < 0.5);
  CHECK(share[1] < 0.6 * share[0]);  // band volume ~ 1/n of the box at a fixed coarse step
}

TEST_CASE("high-resolution extraction at a threshold other than 0 equals the full grid's") {
  const RegularGrid g = make_grid(64, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  std::vector<float> full(std::size_t(g.num_nodes()));
  for (std::int64_t i = 0; i < g.num_nodes(); ++i) full[std::size_t(i)] = shape(g.node(i));
  HighresOptions o;
  o.coarse_step = 5;
  o.threshold = 0.05f;
  check_identical(extract_highres(analytic, g, o), marching_tets(g, full.data(), 0.05f));
}

TEST_CASE("high-resolution extraction of a network equals the full grid's and does not depend on threads") {
  NeusModel model(ModelConfig::small(), 7);
  const RegularGrid g = make_grid(72, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const std::vector<float> full = evaluate_grid(model, g);
  const MarchingTetsResult ref = marching_tets(g, full.data(), 0.f);
  REQUIRE(ref.F.rows() > 0);
  HighresOptions o;
  o.coarse_step = 8;
  MarchingTetsResult one, two;
  {
    ThreadScope ts(1);
    one = extract_highres(model, g, o);
  }
  {
    ThreadScope ts(2);
    two = extract_highres(model, g, o);
  }
  check_identical(one, ref);
  check_identical(two, ref);
  CHECK(topology_report(one.V, one.F).watertight);
}

TEST_CASE("high-resolution extraction rejects bad options") {
  const RegularGrid g = make_grid(16, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  HighresOptions o;
  o.coarse_step = 17;
  CHECK_THROWS_WITH(extract_highres(analytic, g, o), doctest::Contains("coarse_step"));
  o.coarse_step = 4;
  o.band = 0.f;
  CHECK_THROWS_WITH(extract_highres(analytic, g, o), doctest::Contains("band"));
  CHECK(default_coarse_step(512) == 4);
  CHECK(default_coarse_step(2048) == 8);
}

}  // namespace test_highres
