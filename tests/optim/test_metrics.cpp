#include <doctest/doctest.h>

#include <cmath>

#include <mneu/optim/metrics.hpp>

namespace test_metrics {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

// The square [x0, x1] x [0, 1] in the plane z = z0, cut into n x n cells of two triangles each.
Mesh square(int n, float z0, float x0 = 0, float x1 = 1) {
  Mesh m;
  m.V.resize((n + 1) * (n + 1), 3);
  for (int j = 0; j <= n; ++j)
    for (int i = 0; i <= n; ++i) m.V.row(j * (n + 1) + i) << x0 + (x1 - x0) * float(i) / float(n), float(j) / float(n), z0;
  m.F.resize(2 * n * n, 3);
  int f = 0;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int a = j * (n + 1) + i, b = a + 1, c = a + n + 1, d = c + 1;
      m.F.row(f++) << a, b, d;
      m.F.row(f++) << a, d, c;
    }
  return m;
}

}  // namespace

TEST_CASE("surface Chamfer: ~0 between two triangulations of one surface, 2 h^2 between parallel copies") {
  const Mesh coarse = square(1, 0), fine = square(7, 0);
  const auto same = optim::surface_chamfer(coarse, fine, 20000);
  CHECK(same.total() < 1e-12);
  // The vertex spacing of `fine` is 1/7: a vertex-based Chamfer would sit near (1/7)^2 / 6 here.
  const double h = 0.01;
  const auto apart = optim::surface_chamfer(coarse, square(7, float(h)), 20000);
  CHECK(apart.a_to_b == doctest::Approx(h * h).epsilon(1e-4));
  CHECK(apart.b_to_a == doctest::Approx(h * h).epsilon(1e-4));
  CHECK(apart.total() == doctest::Approx(2 * h * h).epsilon(1e-4));
}

TEST_CASE("surface Chamfer: half a square against the whole, analytic in each direction") {
  // From uniform points of [0,1]^2 to the half x <= 0.5: d = max(0, x - 0.5), E[d^2] = (1/2)^3 / 3 = 1/24.
  // From the half to the whole: 0.
  const auto c = optim::surface_chamfer(square(4, 0), square(2, 0, 0, 0.5f), 100000);
  CHECK(c.a_to_b == doctest::Approx(1.0 / 24).epsilon(0.02));
  CHECK(c.b_to_a < 1e-12);
  // Deterministic for a seed, and the seed matters.
  CHECK(optim::surface_chamfer(square(4, 0), square(2, 0, 0, 0.5f), 100000).a_to_b == c.a_to_b);
  CHECK(optim::surface_chamfer(square(4, 0), square(2, 0, 0, 0.5f), 100000, 99).a_to_b != c.a_to_b);
}

TEST_CASE("surface Chamfer: bad input is an error") {
  CHECK_THROWS(optim::surface_chamfer(Mesh{}, square(1, 0)));
  CHECK_THROWS(optim::surface_chamfer(square(1, 0), square(1, 0), 0));
}

TEST_CASE("rays_near_points: half-lines within the margin are flagged, far ones and ones pointing away are not") {
  Tensorf P(1, 3);
  P << 0, 0, 0;
  Tensorf R(5, 6);
  R << 0, 0, -5, 0, 0, 1,     // through the point
      0.09f, 0, -5, 0, 0, 1,  // passes 0.09 from it (margin 0.1)
      0.5f, 0, -5, 0, 0, 1,   // passes 0.5 from it
      0, 0, 5, 0, 0, 1,       // the point is behind the origin: distance 5
      0, 0, 5, 0, 0, -2;      // towards it, direction not unit
  const auto near = optim::rays_near_points(R, P, 0.1f);
  REQUIRE(near.size() == 5);
  CHECK(near[0] == 1);
  CHECK(near[1] == 1);
  CHECK(near[2] == 0);
  CHECK(near[3] == 0);
  CHECK(near[4] == 1);
  CHECK(optim::rays_near_points(R, Tensorf(0, 3), 0.1f) == std::vector<std::uint8_t>(5, 0));
  CHECK_THROWS(optim::rays_near_points(R, P, 0.f));
}

}  // namespace test_metrics
