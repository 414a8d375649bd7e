// Marching tetrahedra (paper Sec. 3.2): topology, geometry bounds, gradients, determinism.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <functional>
#include <random>
#include <set>
#include <vector>

#include <Eigen/Dense>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_marching_tets {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

using Sdf = std::function<double(const Eigen::Vector3d&)>;

// Node values sampled in double at the grid's float node positions, then stored as S.
template <class S>
std::vector<S> sample(const RegularGrid& g, const Sdf& f) {
  std::vector<S> v(std::size_t(g.num_nodes()));
  for (int64_t i = 0; i < g.num_nodes(); ++i) v[std::size_t(i)] = S(f(g.node(i).cast<double>()));
  return v;
}

double sphere(const Eigen::Vector3d& x) { return x.norm() - 0.5; }

template <class S>
double linear_loss(const MarchingTetsResultT<S>& r, const Tensor<double>& c) {
  double L = 0;
  for (int64_t v = 0; v < r.V.rows(); ++v)
    for (int a = 0; a < 3; ++a) L += c(v, a) * double(r.V(v, a));
  return L;
}

void check_clean(const MarchingTetsResult& r, int64_t euler, int64_t components) {
  REQUIRE(r.V.rows() > 0);
  CHECK(r.V.allFinite());
  const TopologyReport t = topology_report(r.V, r.F);
  CHECK(t.watertight);
  CHECK(t.consistently_oriented);
  CHECK(t.duplicate_vertices == 0);
  CHECK(t.zero_area_faces == 0);
  CHECK(t.unreferenced_vertices == 0);
  CHECK(t.euler == euler);
  CHECK(t.components == components);
}

template <class T>
bool same_bytes(const T& a, const T& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(*a.data()) * std::size_t(a.size())) == 0;
}

}  // namespace

TEST_CASE("case table: every triangle faces the outside corners of its tet, in either tet orientation") {
  std::mt19937 rng(7);
  std::normal_distribution<double> N01;
  int checked = 0;
  for (int trial = 0; trial < 400; ++trial) {
    TetMesh tm;
    tm.nodes.resize(4, 3);
    for (int q = 0; q < 4; ++q)
      for (int a = 0; a < 3; ++a) tm.nodes(q, a) = float(N01(rng));
    tm.tets.resize(1, 4);
    tm.tets << 0, 1, 2, 3;
    std::vector<double> val(4);
    for (double& x : val) x = N01(rng);
    const auto r = marching_tets(tm, val.data());
    int out = 0;
    for (double x : val) out += x > 0;
    CHECK(r.F.rows() == (out == 0 || out == 4 ? 0 : out == 2 ? 2 : 1));
    CHECK(r.V.rows() == (out == 0 || out == 4 ? 0 : out == 2 ? 4 : 3));
    // The gradient of the linear interpolant on the tet is the outward direction.
    Eigen::Matrix4d A;
    Eigen::Vector4d b;
    for (int q = 0; q < 4; ++q) {
      A.row(q) << double(tm.nodes(q, 0)), double(tm.nodes(q, 1)), double(tm.nodes(q, 2)), 1.0;
      b[q] = val[std::size_t(q)];
    }
    const Eigen::Vector3d grad = A.fullPivLu().solve(b).head<3>();
    for (int64_t f = 0; f < r.F.rows(); ++f) {
      const Eigen::Vector3d p0 = r.V.row(r.F(f, 0)).transpose(), p1 = r.V.row(r.F(f, 1)).transpose(),
                            p2 = r.V.row(r.F(f, 2)).transpose();
      CHECK((p1 - p0).cross(p2 - p0).dot(grad) > 0);
      ++checked;
    }
  }
  CHECK(checked > 300);
}

TEST_CASE("extracted sphere is a clean closed surface within the interpolation bound of radius 0.5") {
  // The sdf |x| - r is convex, so its linear interpolant on an edge lies above it: every vertex is inside
  // or on the sphere. On an edge of length L <= sqrt(3) h, |f - lerp| <= L^2/8 * max f'' and
  // f'' <= 1/|x| <= 1/(r - L), so r - |p| <= 3 h^2 / (8 (r - sqrt(3) h)); the weight clamp may move a
  // vertex by kWeightClamp * sqrt(3) h either way; float rounding adds ~1e-7.
  const double r0 = 0.5;
  for (int n : {32, 64}) {
    CAPTURE(n);
    const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
    const std::vector<float> vals = sample<float>(g, sphere);
    const MarchingTetsResult r = marching_tets(g, vals.data());
    check_clean(r, 2, 1);
    const double h = 2.0 / (n - 1), L = std::sqrt(3.0) * h;
    const double clamp = kWeightClamp * L + 1e-6;
    const double inward = 3 * h * h / (8 * (r0 - L)) + clamp;
    double min_r = 1e9, max_r = 0;
    for (int64_t v = 0; v < r.V.rows(); ++v) {
      const double rad = r.V.row(v).cast<double>().norm();
      min_r = std::min(min_r, rad);
      max_r = std::max(max_r, rad);
    }
    MESSAGE("n = " << n << ": radius in [" << min_r << ", " << max_r << "], bound [" << r0 - inward << ", "
                   << r0 + clamp << "]");
    CHECK(min_r >= r0 - inward);
    CHECK(max_r <= r0 + clamp);
    // Outward orientation: every face normal points away from the centre, and the enclosed volume lies
    // between the balls of radius min_r and max_r (the surface is star-shaped around the centre).
    for (int64_t f = 0; f < r.F.rows(); ++f) {
      const Eigen::Vector3d p0 = r.V.row(r.F(f, 0)).transpose().cast<double>(),
                          p1 = r.V.row(r.F(f, 1)).transpose().cast<double>(),
                          p2 = r.V.row(r.F(f, 2)).transpose().cast<double>();
      if (!((p1 - p0).cross(p2 - p0).dot(p0 + p1 + p2) > 0)) {
        FAIL_CHECK("face " << f << " points inwards");
        break;
      }
    }
    const double vol = signed_volume(r.V, r.F), ball = 4.0 / 3.0 * M_PI;
    CHECK(vol > ball * std::pow(min_r, 3));
    CHECK(vol < ball * std::pow(max_r, 3));
    CHECK(vol == doctest::Approx(ball * std::pow(r0, 3)).epsilon(3 * inward / r0));
  }
}

TEST_CASE("threshold s shifts the level set: s = 0.1 on |x| - 0.5 gives the sphere of radius 0.6") {
  const RegularGrid g = make_grid(32, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  const std::vector<float> vals = sample<float>(g, sphere);
  const MarchingTetsResult r = marching_tets(g, vals.data(), 0.1f);
  check_clean(r, 2, 1);
  double err = 0;
  for (int64_t v = 0; v < r.V.rows(); ++v)
    err = std::max(err, std::abs(r.V.row(v).cast<double>().norm() - 0.6));
  CHECK(err < 0.005);
}

TEST_CASE("extracted torus (R = 0.5, r = 0.2) is watertight with Euler characteristic 0") {
  const RegularGrid g = make_grid(64, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  const auto vals = sample<float>(g, [](const Eigen::Vector3d& x) {
    return std::hypot(std::hypot(x[0], x[1]) - 0.5, x[2]) - 0.2;
  });
  check_clean(marching_tets(g, vals.data()), 0, 1);
}

TEST_CASE("two separate spheres give two components and Euler characteristic 4") {
  const RegularGrid g = make_grid(32, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  const auto vals = sample<float>(g, [](const Eigen::Vector3d& x) {
    const Eigen::Vector3d c(0.45, 0, 0);
    return std::min((x - c).norm(), (x + c).norm()) - 0.3;
  });
  const MarchingTetsResult r = marching_tets(g, vals.data());
  check_clean(r, 4, 2);
  int32_t count = 0;
  const std::vector<int32_t> lab = face_components(r.F, &count);
  CHECK(count == 2);
  for (int64_t f = 0; f < r.F.rows(); ++f)  // component 0 holds the first face, all on one side
    CHECK((lab[std::size_t(f)] == lab[0]) == (r.V(r.F(f, 0), 0) * r.V(r.F(0, 0), 0) > 0));
}

TEST_CASE("values exactly at the threshold: closed, finite, no zero-area faces, no duplicate vertices") {
  SUBCASE("a box whose faces pass through nodes (every surface node has value exactly 0)") {
    // n = 17 over [-1,1]: node coordinates are multiples of 1/8, so max|x_i| - 0.5 is exact.
    const RegularGrid g = make_grid(17, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
    const auto vals =
        sample<float>(g, [](const Eigen::Vector3d& x) { return x.cwiseAbs().maxCoeff() - 0.5; });
    CHECK(std::count(vals.begin(), vals.end(), 0.f) == 9 * 9 * 9 - 7 * 7 * 7);
    const MarchingTetsResult r = marching_tets(g, vals.data());
    check_clean(r, 2, 1);
    // Every crossing edge runs from a 0 node (inside) to a +1/8 node: w is clamped to kWeightClamp of the
    // way from the 0 node (w = kWeightClamp when it is node a, 1 - kWeightClamp when it is node b).
    int64_t clamped = 0;
    for (int64_t v = 0; v < r.V.rows(); ++v) {
      const bool zero_at_a = vals[std::size_t(r.edge(v, 0))] == 0.f;
      const float expect = zero_at_a ? float(kWeightClamp) : float(1 - kWeightClamp);
      const float other = vals[std::size_t(r.edge(v, zero_at_a ? 1 : 0))];
      clamped += std::abs(r.w[v] - expect) < 1e-7f && other == 0.125f;
    }
    CHECK(clamped == r.V.rows());
  }
  SUBCASE("sphere values quantised to 1/16 (many nodes exactly 0)") {
    const RegularGrid g = make_grid(33, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
    auto vals = sample<float>(g, sphere);
    for (float& x : vals) x = std::round(x * 16.f) / 16.f;
    CHECK(std::count(vals.begin(), vals.end(), 0.f) > 100);
    check_clean(marching_tets(g, vals.data()), 2, 1);
  }
  SUBCASE("a single node exactly at s is inside: a tiny closed surface around it, one vertex per edge") {
    const RegularGrid g = make_grid(3, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
    std::vector<float> vals(27, 1.f);
    vals[13] = 0.f;  // the centre node
    const MarchingTetsResult r = marching_tets(g, vals.data());
    CHECK(r.V.rows() == 14);  // a Kuhn grid node has 14 edges
    check_clean(r, 2, 1);
    double worst = 0;  // relative deviation of |p - centre| from kWeightClamp * edge length
    for (int64_t v = 0; v < r.V.rows(); ++v) {
      const double len = (g.node(r.edge(v, 1)) - g.node(r.edge(v, 0))).cast<double>().norm();
      worst = std::max(worst, std::abs(r.V.row(v).cast<double>().norm() / (kWeightClamp * len) - 1));
    }
    CHECK(worst < 1e-3);
  }
  SUBCASE("equal values across edges, all inside or all outside: no crossing, empty mesh") {
    const RegularGrid g = make_grid(5, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
    for (float c : {0.f, -1.f, 2.f}) {
      const std::vector<float> vals(125, c);
      const MarchingTetsResult r = marching_tets(g, vals.data());
      CHECK(r.V.rows() == 0);
      CHECK(r.F.rows() == 0);
    }
  }
}

TEST_CASE("a non-finite value on a crossing edge is an error naming the node; elsewhere it is ignored") {
  const RegularGrid g = make_grid(5, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  std::vector<float> vals(125, -1.f);
  vals[0] = std::nanf("");  // NaN counts as inside; surrounded by inside nodes it yields nothing
  CHECK(marching_tets(g, vals.data()).V.rows() == 0);
  vals[1] = 1.f;  // now the edge (0, 1) crosses
  CHECK_THROWS_AS(marching_tets(g, vals.data()), mneu::Error);
  try {
    marching_tets(g, vals.data());
  } catch (const mneu::Error& e) {
    CHECK(e.where == "node 0");
  }
}

TEST_CASE("backward matches central finite differences of the extraction (double), and float agrees") {
  // The extraction is templated on the value type: the check runs the whole extraction in double at
  // values +- eps (eps = 1e-6, where the topology is unchanged) rather than re-deriving positions, so it
  // also tests which nodes receive which gradient. The float path runs the same code in float.
  const RegularGrid g = make_grid(9, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  const Sdf f = [](const Eigen::Vector3d& x) {
    return (x - Eigen::Vector3d(0.1, -0.05, 0.08)).norm() - 0.55 +
           0.12 * std::sin(2.1 * x[0] + 0.3) * std::cos(1.7 * x[1] - 0.2) * std::sin(1.3 * x[2] + 0.5);
  };
  const std::vector<float> vf = sample<float>(g, f);
  const std::vector<double> vd(vf.begin(), vf.end());  // the same values, exactly
  const auto rd = marching_tets(g, vd.data());
  REQUIRE(rd.V.rows() > 50);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> U(-1, 1);
  Tensor<double> c(rd.V.rows(), 3);
  for (int64_t i = 0; i < c.size(); ++i) c.data()[i] = U(rng);
  const auto gd = marching_tets_backward(g, vd.data(), 0.0, rd, c);

  std::set<int64_t> crossing;
  for (int64_t v = 0; v < rd.edge.rows(); ++v) crossing.insert({rd.edge(v, 0), rd.edge(v, 1)});
  CHECK(gd.node == std::vector<int64_t>(crossing.begin(), crossing.end()));

  const double eps = 1e-6;
  int compared = 0, skipped = 0;
  for (std::size_t q = 0; q < gd.node.size(); ++q) {
    const int64_t j = gd.node[q];
    bool clamped = false;  // the backward is straight-through at the clamp: no FD comparison there
    for (int64_t v = 0; v < rd.edge.rows(); ++v)
      if ((rd.edge(v, 0) == j || rd.edge(v, 1) == j) &&
          (rd.w[v] < kWeightClamp + 1e-4 || rd.w[v] > 1 - kWeightClamp - 1e-4))
        clamped = true;
    std::vector<double> vp = vd, vm = vd;
    vp[std::size_t(j)] += eps;
    vm[std::size_t(j)] -= eps;
    const auto rp = marching_tets(g, vp.data()), rm = marching_tets(g, vm.data());
    if (clamped || rp.F != rd.F || rm.F != rd.F || rp.edge != rd.edge || rm.edge != rd.edge) {
      ++skipped;
      continue;
    }
    const double fd = (linear_loss(rp, c) - linear_loss(rm, c)) / (2 * eps);
    CHECK(gd.grad[q] == doctest::Approx(fd).epsilon(1e-3).scale(1e-2));  // |diff| <= 1e-3 max(|fd|, 1e-2)
    ++compared;
  }
  MESSAGE(compared << " nodes compared, " << skipped << " skipped");
  CHECK(compared >= int(0.9 * double(gd.node.size())));

  // Nodes off the crossing edges: the extraction does not depend on them at all.
  int off = 0;
  for (int64_t j = 0; j < g.num_nodes() && off < 20; j += 7) {
    if (crossing.count(j)) continue;
    std::vector<double> vp = vd;
    vp[std::size_t(j)] += 1e-3;
    CHECK(linear_loss(marching_tets(g, vp.data()), c) == linear_loss(rd, c));
    ++off;
  }

  // The float path: same topology, gradient equal to the double one within float rounding.
  const auto rf = marching_tets(g, vf.data());
  REQUIRE(rf.edge == rd.edge);
  REQUIRE(rf.F == rd.F);
  const auto gf = marching_tets_backward(g, vf.data(), 0.f, rf, Tensor<float>(c.cast<float>()));
  REQUIRE(gf.node == gd.node);
  for (std::size_t q = 0; q < gf.node.size(); ++q)
    CHECK(double(gf.grad[q]) == doctest::Approx(gd.grad[q]).epsilon(1e-3).scale(1e-2));
}

TEST_CASE("the TetMesh path gives the same mesh, bit for bit, as the regular grid it was converted from") {
  mneu::ThreadScope scope(2);
  const RegularGrid g = make_grid(66, Eigen::Vector3f(-1, -0.9f, -1.1f), Eigen::Vector3f(1, 1.1f, 0.9f));
  const auto vals = sample<float>(g, [](const Eigen::Vector3d& x) {
    return std::hypot(std::hypot(x[0], x[1]) - 0.5, x[2]) - 0.2 + 0.05 * std::sin(9 * x[0]);
  });
  const TetMesh tm = to_tet_mesh(g);
  CHECK(tm.tets.rows() == 6 * 65 * 65 * 65);
  const MarchingTetsResult a = marching_tets(g, vals.data()), b = marching_tets(tm, vals.data());
  REQUIRE(a.V.rows() > 1000);
  CHECK(same_bytes(a.V, b.V));
  CHECK(same_bytes(a.F, b.F));
  CHECK(same_bytes(a.edge, b.edge));
  CHECK(same_bytes(a.w, b.w));
  // Reversing every tet's orientation must not change the surface's orientation.
  TetMesh flipped = tm;
  flipped.tets.col(1).swap(flipped.tets.col(2));
  const MarchingTetsResult c = marching_tets(flipped, vals.data());
  CHECK(same_bytes(a.V, c.V));
  CHECK(signed_volume(c.V, c.F) == doctest::Approx(signed_volume(a.V, a.F)));
  CHECK(topology_report(c.V, c.F).consistently_oriented);
}

TEST_CASE("extraction and backward give the same bytes with 1 and 2 threads") {
  const RegularGrid g = make_grid(64, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
  const auto vals = sample<float>(g, [](const Eigen::Vector3d& x) {
    return x.norm() - 0.6 + 0.1 * std::sin(7 * x[0]) * std::sin(5 * x[1] + 1) * std::cos(6 * x[2]);
  });
  auto run = [&](int threads) {
    mneu::ThreadScope scope(threads);
    MarchingTetsResult r = marching_tets(g, vals.data());
    Tensor<float> dV(r.V.rows(), 3);
    for (int64_t i = 0; i < dV.size(); ++i) dV.data()[i] = std::sin(float(i));
    return std::make_pair(r, marching_tets_backward(g, vals.data(), 0.f, r, dV));
  };
  const auto [r1, g1] = run(1);
  const auto [r2, g2] = run(2);
  REQUIRE(r1.V.rows() > 1000);
  CHECK(same_bytes(r1.V, r2.V));
  CHECK(same_bytes(r1.F, r2.F));
  CHECK(same_bytes(r1.edge, r2.edge));
  CHECK(same_bytes(r1.w, r2.w));
  CHECK(g1.node == g2.node);
  CHECK(std::memcmp(g1.grad.data(), g2.grad.data(), g1.grad.size() * sizeof(float)) == 0);
}

TEST_CASE("grid helpers: node positions, chunked positions, bad grids and bad tets are errors") {
  const RegularGrid g = make_grid(5, Eigen::Vector3f(0, -1, 2), Eigen::Vector3f(1, 1, 6));
  CHECK(g.num_nodes() == 125);
  CHECK(g.node(0) == Eigen::Vector3f(0, -1, 2));
  CHECK(g.node(124) == Eigen::Vector3f(1, 1, 6));
  CHECK(g.node((1 * 5 + 2) * 5 + 3) == Eigen::Vector3f(0.25f, 0.f, 5.f));
  std::vector<float> xyz(3 * 10);
  grid_positions(g, 40, 50, xyz.data());
  for (int i = 0; i < 10; ++i)
    CHECK(Eigen::Vector3f(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]) == g.node(40 + i));
  CHECK_THROWS_AS(grid_positions(g, 120, 126, xyz.data()), mneu::Error);
  CHECK_THROWS_AS(make_grid(1, Eigen::Vector3f::Zero(), Eigen::Vector3f::Ones()), mneu::Error);
  CHECK_THROWS_AS(make_grid(4, Eigen::Vector3f::Ones(), Eigen::Vector3f::Ones()), mneu::Error);
  TetMesh tm;
  tm.nodes.resize(4, 3);
  tm.nodes << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1;
  tm.tets.resize(1, 4);
  tm.tets << 0, 1, 2, 4;
  const float v[4] = {-1, 1, 1, 1};
  CHECK_THROWS_AS(marching_tets(tm, v), mneu::Error);
  tm.tets << 0, 1, 2, 2;  // zero volume, crossing
  CHECK_THROWS_AS(marching_tets(tm, v), mneu::Error);
}

TEST_CASE("topology_report on hand-made meshes: closed tetrahedron, flipped face, hole, duplicates") {
  Tensor<float> V(4, 3);
  V << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1;
  Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor> F(4, 3);
  F << 0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3;
  TopologyReport t = topology_report(V, F);
  CHECK(t.watertight);
  CHECK(t.consistently_oriented);
  CHECK(t.euler == 2);
  CHECK(t.components == 1);
  CHECK(signed_volume(V, F) == doctest::Approx(1.0 / 6));
  auto flipped = F;
  std::swap(flipped(3, 1), flipped(3, 2));
  CHECK(topology_report(V, flipped).watertight);
  CHECK_FALSE(topology_report(V, flipped).consistently_oriented);
  const Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor> open = F.topRows(3);
  t = topology_report(V, open);
  CHECK_FALSE(t.watertight);
  CHECK(t.boundary_edges == 3);
  CHECK(t.euler == 1);
  Tensor<float> V2(5, 3);
  V2 << V, Eigen::RowVector3f(1, 0, 0);
  Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor> F2(5, 3);
  F2 << F, 1, 4, 2;
  t = topology_report(V2, F2);
  CHECK(t.duplicate_vertices == 1);
  CHECK(t.zero_area_faces == 1);  // (1, 4, 2) with v1 == v4 is degenerate
  CHECK(t.nonmanifold_edges == 1);  // and it is the third face on edge (1, 2)
  CHECK_FALSE(t.watertight);
  Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor> two(2, 3);
  two << 0, 1, 2, 3, 4, 5;
  int32_t count = 0;
  CHECK(face_components(two, &count) == std::vector<int32_t>{0, 1});
  CHECK(count == 2);
}

}  // namespace test_marching_tets
