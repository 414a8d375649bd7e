#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <random>

#include <mneu/mesh/closest_point.hpp>

namespace test_closest_point {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Vector3d;

namespace {

// The closest point by brute force: a dense barycentric lattice of the triangle (edges included).
double lattice_d2(const Vector3d& p, const Vector3d& a, const Vector3d& b, const Vector3d& c, int n = 400) {
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= n; ++i)
    for (int j = 0; i + j <= n; ++j) {
      const double u = double(i) / n, v = double(j) / n;
      best = std::min(best, ((1 - u - v) * a + u * b + v * c - p).squaredNorm());
    }
  return best;
}

}  // namespace

TEST_CASE("closest_point_on_triangle: the distance of a dense lattice, and a feature its weights agree with") {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> U(-1, 1);
  for (int k = 0; k < 200; ++k) {
    const Vector3d a(U(rng), U(rng), U(rng)), b(U(rng), U(rng), U(rng)), c(U(rng), U(rng), U(rng));
    const Vector3d p = 1.5 * Vector3d(U(rng), U(rng), U(rng));
    const TrianglePoint t = closest_point_on_triangle(p, a, b, c);
    CAPTURE(k);
    CHECK(t.w[0] + t.w[1] + t.w[2] == doctest::Approx(1.0).epsilon(1e-12));
    for (double w : t.w) CHECK(w >= -1e-12);
    const double d2 = (t.point(a, b, c) - p).squaredNorm();
    CHECK(d2 <= lattice_d2(p, a, b, c) + 1e-12);  // never farther than the lattice's best
    CHECK(d2 >= lattice_d2(p, a, b, c) - 0.02);   // and the lattice's spacing away from it at most
    const int zeros = (t.w[0] == 0) + (t.w[1] == 0) + (t.w[2] == 0);
    if (t.feature == TrianglePoint::Interior) CHECK(zeros == 0);
    else if (t.feature <= TrianglePoint::EdgeCA) CHECK(zeros == 1);
    else CHECK(t.w[t.feature - TrianglePoint::VertexA] == 1.0);
  }
}

TEST_CASE("closest_point_on_triangle: regions of vertices, edges and the face are named exactly") {
  const Vector3d a(0, 0, 0), b(1, 0, 0), c(0, 1, 0);
  CHECK(closest_point_on_triangle({-1, -1, 0.5}, a, b, c).feature == TrianglePoint::VertexA);
  CHECK(closest_point_on_triangle({2, -0.5, 0}, a, b, c).feature == TrianglePoint::VertexB);
  CHECK(closest_point_on_triangle({-0.2, 3, 0}, a, b, c).feature == TrianglePoint::VertexC);
  const TrianglePoint ab = closest_point_on_triangle({0.3, -1, 0}, a, b, c);
  CHECK(ab.feature == TrianglePoint::EdgeAB);
  CHECK(ab.w[1] == doctest::Approx(0.3));
  CHECK(closest_point_on_triangle({1, 1, 0}, a, b, c).feature == TrianglePoint::EdgeBC);
  CHECK(closest_point_on_triangle({-1, 0.4, 0}, a, b, c).feature == TrianglePoint::EdgeCA);
  const TrianglePoint in = closest_point_on_triangle({0.2, 0.3, 5}, a, b, c);
  CHECK(in.feature == TrianglePoint::Interior);
  CHECK((in.point(a, b, c) - Vector3d(0.2, 0.3, 0)).norm() < 1e-15);
}

TEST_CASE("closest_point_on_triangle: a zero-area triangle gives the closest point of its edges") {
  // Collinear: the segment from (0,0,0) to (2,0,0) with its midpoint as the third vertex.
  const Vector3d a(0, 0, 0), b(2, 0, 0), c(1, 0, 0);
  const TrianglePoint t = closest_point_on_triangle({1.5, 1, 0}, a, b, c);
  CHECK((t.point(a, b, c) - Vector3d(1.5, 0, 0)).norm() < 1e-12);
  const TrianglePoint e = closest_point_on_triangle({3, 1, 0}, a, b, c);
  CHECK(e.feature == TrianglePoint::VertexB);
  // All three vertices coincident: that point.
  const Vector3d q(0.5, 0.5, 0.5);
  const TrianglePoint z = closest_point_on_triangle({0, 0, 0}, q, q, q);
  CHECK((z.point(q, q, q) - q).norm() < 1e-15);
  CHECK(z.feature >= TrianglePoint::VertexA);
}

}  // namespace test_closest_point
