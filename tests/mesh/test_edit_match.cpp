#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <map>
#include <numeric>
#include <random>
#include <set>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/sample.hpp>

namespace test_edit_match {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

using V3 = Eigen::Vector3d;

// Colours linear in position (so barycentric interpolation reproduces them exactly on flat facets).
void color_by_position(Mesh& m) {
  m.C.resize(m.V.rows(), 4);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    m.C.row(i) << 0.5f + 0.4f * m.V(i, 0), 0.5f + 0.4f * m.V(i, 1), 0.5f + 0.4f * m.V(i, 2), 1.f;
}

// Splits every triangle into four at its edge midpoints; new vertices (and colours) are edge averages,
// projected to the sphere of radius R when R > 0 (icosphere refinement), left on the flat facet otherwise.
Mesh subdivide(const Mesh& m, double R) {
  std::vector<Eigen::RowVector3f> V;
  std::vector<Eigen::RowVector4f> C;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    V.push_back(m.V.row(i));
    if (m.has_colors()) C.push_back(m.C.row(i));
  }
  std::map<std::pair<int, int>, int> mid;
  auto midpoint = [&](int a, int b) {
    const auto key = std::minmax(a, b);
    auto it = mid.find(key);
    if (it != mid.end()) return it->second;
    Eigen::RowVector3f p = 0.5f * (V[std::size_t(a)] + V[std::size_t(b)]);
    if (R > 0) p *= float(R / p.norm());
    V.push_back(p);
    if (m.has_colors()) C.push_back(0.5f * (C[std::size_t(a)] + C[std::size_t(b)]));
    return mid[key] = int(V.size()) - 1;
  };
  std::vector<std::array<int, 3>> F;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
    const int a = m.F(f, 0), b = m.F(f, 1), c = m.F(f, 2);
    const int ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
    F.push_back({a, ab, ca});
    F.push_back({ab, b, bc});
    F.push_back({ca, bc, c});
    F.push_back({ab, bc, ca});
  }
  Mesh out;
  out.V.resize(Eigen::Index(V.size()), 3);
  for (std::size_t i = 0; i < V.size(); ++i) out.V.row(Eigen::Index(i)) = V[i];
  out.F.resize(Eigen::Index(F.size()), 3);
  for (std::size_t f = 0; f < F.size(); ++f) out.F.row(Eigen::Index(f)) << F[f][0], F[f][1], F[f][2];
  if (m.has_colors()) {
    out.C.resize(Eigen::Index(C.size()), 4);
    for (std::size_t i = 0; i < C.size(); ++i) out.C.row(Eigen::Index(i)) = C[i];
  }
  return out;
}

// An icosahedron refined `level` times, on the sphere of radius R, counter-clockwise seen from outside.
Mesh icosphere(int level, double R = 1.0) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  const double v[12][3] = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                           {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  const int f[20][3] = {{0, 11, 5}, {0, 5, 1}, {0, 1, 7}, {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                        {11, 10, 2}, {10, 7, 6}, {7, 1, 8}, {3, 9, 4}, {3, 4, 2}, {3, 2, 6}, {3, 6, 8},
                        {3, 8, 9}, {4, 9, 5}, {2, 4, 11}, {6, 2, 10}, {8, 6, 7}, {9, 8, 1}};
  Mesh m;
  m.V.resize(12, 3);
  for (int i = 0; i < 12; ++i) {
    const double n = std::sqrt(v[i][0] * v[i][0] + v[i][1] * v[i][1] + v[i][2] * v[i][2]);
    for (int k = 0; k < 3; ++k) m.V(i, k) = float(R * v[i][k] / n);
  }
  m.F.resize(20, 3);
  for (int i = 0; i < 20; ++i) m.F.row(i) << f[i][0], f[i][1], f[i][2];
  for (int l = 0; l < level; ++l) m = subdivide(m, R);
  color_by_position(m);
  return m;
}

// An axis-aligned cube of side s centred at c: 8 vertices, 12 outward triangles.
Mesh cube(const V3& c, double s) {
  Mesh m;
  m.V.resize(8, 3);
  for (int i = 0; i < 8; ++i)
    for (int k = 0; k < 3; ++k) m.V(i, k) = float(c[k] + ((i >> k) & 1 ? 0.5 : -0.5) * s);
  const int f[12][3] = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                        {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  m.F.resize(12, 3);
  for (int i = 0; i < 12; ++i) m.F.row(i) << f[i][0], f[i][1], f[i][2];
  m.C = Tensor<float>::Constant(8, 4, 0.2f);
  return m;
}

Mesh concat(const Mesh& a, const Mesh& b) {
  Mesh m;
  m.V.resize(a.V.rows() + b.V.rows(), 3);
  m.V << a.V, b.V;
  m.F.resize(a.F.rows() + b.F.rows(), 3);
  m.F.topRows(a.F.rows()) = a.F;
  m.F.bottomRows(b.F.rows()) = b.F.array() + std::int32_t(a.V.rows());
  m.C.resize(m.V.rows(), 4);
  m.C << a.C, b.C;
  return m;
}

// Keeps the listed vertices (in a new order) and the faces all of whose vertices are kept.
Mesh take_vertices(const Mesh& m, const std::vector<int>& keep) {
  std::vector<int> where(std::size_t(m.V.rows()), -1);
  Mesh out;
  out.V.resize(Eigen::Index(keep.size()), 3);
  out.C.resize(Eigen::Index(keep.size()), 4);
  for (std::size_t i = 0; i < keep.size(); ++i) {
    where[std::size_t(keep[i])] = int(i);
    out.V.row(Eigen::Index(i)) = m.V.row(keep[i]);
    out.C.row(Eigen::Index(i)) = m.C.row(keep[i]);
  }
  std::vector<std::array<int, 3>> F;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
    const int a = where[std::size_t(m.F(f, 0))], b = where[std::size_t(m.F(f, 1))], c = where[std::size_t(m.F(f, 2))];
    if (a >= 0 && b >= 0 && c >= 0) F.push_back({a, b, c});
  }
  out.F.resize(Eigen::Index(F.size()), 3);
  for (std::size_t f = 0; f < F.size(); ++f) out.F.row(Eigen::Index(f)) << F[f][0], F[f][1], F[f][2];
  return out;
}

// Independent point-triangle distance: the plane if the projection falls inside, else the nearest edge.
double tri_dist2(const V3& p, const V3& a, const V3& b, const V3& c) {
  const V3 n = (b - a).cross(c - a).normalized();
  const V3 q = p - n * n.dot(p - a);
  const bool inside = n.dot((b - a).cross(q - a)) >= 0 && n.dot((c - b).cross(q - b)) >= 0 &&
                      n.dot((a - c).cross(q - c)) >= 0;
  if (inside) return (p - q).squaredNorm();
  auto seg = [&](const V3& u, const V3& v) {
    const double t = std::clamp((p - u).dot(v - u) / (v - u).squaredNorm(), 0.0, 1.0);
    return (u + t * (v - u) - p).squaredNorm();
  };
  return std::min({seg(a, b), seg(b, c), seg(c, a)});
}

V3 vrow(const Mesh& m, Eigen::Index i) { return m.V.row(i).cast<double>().transpose(); }

}  // namespace

// ---- sample_surface ------------------------------------------------------------------------------

TEST_CASE("sampled points lie on the mesh surface") {
  const Mesh m = icosphere(3);
  const Tensor<float> P = sample_surface(m, 5000, 7);
  REQUIRE(P.rows() == 5000);
  const auto cp = closest_surface_points(m, P);
  float worst = 0;
  for (const auto& s : cp) worst = std::max(worst, s.d2);
  CHECK(std::sqrt(worst) < 1e-6);
  // And not all in one place: they cover the sphere (mean near the centre).
  CHECK(P.colwise().mean().norm() < 0.05);
}

TEST_CASE("sample counts per face are proportional to area (two triangles of areas 1 and 3)") {
  Mesh m;
  m.V.resize(6, 3);
  m.V << 0, 0, 0, 1, 0, 0, 0, 2, 0,  // area 1
      2, 0, 0, 4, 0, 0, 2, 3, 0;     // area 3
  m.F.resize(2, 3);
  m.F << 0, 1, 2, 3, 4, 5;
  const std::int64_t n = 40000;
  Eigen::VectorXi face;
  const Tensor<float> P = sample_surface(m, n, 11, nullptr, &face);
  REQUIRE(face.size() == n);
  std::int64_t c0 = 0;
  V3 mean0 = V3::Zero();
  for (Eigen::Index i = 0; i < n; ++i) {
    if (face(i) == 0) {
      ++c0;
      mean0 += P.row(i).cast<double>().transpose();
      CHECK(P(i, 0) <= 1.0f);  // the point lies in the face it names
    } else {
      CHECK(P(i, 0) >= 2.0f);
    }
  }
  // Chi-square with one degree of freedom: < 20 fails with probability ~1e-5 for a correct sampler.
  const double e0 = n * 0.25, e1 = n * 0.75, c1 = double(n - c0);
  const double chi2 = (c0 - e0) * (c0 - e0) / e0 + (c1 - e1) * (c1 - e1) / e1;
  CHECK(chi2 < 20);
  // Uniform inside a face: the sample mean is the centroid (1/3, 2/3, 0).
  mean0 /= double(c0);
  CHECK(std::abs(mean0.x() - 1.0 / 3) < 0.015);
  CHECK(std::abs(mean0.y() - 2.0 / 3) < 0.03);
}

TEST_CASE("sampled colours are the barycentric interpolation of the vertex colours") {
  Mesh m = icosphere(2);
  const Tensor<float> P = sample_surface(m, 2000, 3);  // no colours asked: fine
  Tensor<float> C;
  const Tensor<float> P2 = sample_surface(m, 2000, 3, &C);
  CHECK(P2 == P);
  REQUIRE(C.rows() == 2000);
  REQUIRE(C.cols() == 4);
  double worst = 0;
  for (Eigen::Index i = 0; i < P.rows(); ++i) {  // colours are linear in position
    worst = std::max<double>(worst, std::abs(C(i, 0) - (0.5f + 0.4f * P(i, 0))));
    worst = std::max<double>(worst, std::abs(C(i, 2) - (0.5f + 0.4f * P(i, 2))));
    worst = std::max<double>(worst, std::abs(C(i, 3) - 1.f));
  }
  CHECK(worst < 1e-5);
  m.C.resize(0, 4);
  sample_surface(m, 10, 3, &C);
  CHECK(C.rows() == 0);
}

TEST_CASE("sample_surface is deterministic for a seed with 1 and 2 threads, and the seed matters") {
  const Mesh m = icosphere(3);
  Tensor<float> a, b, ca, cb;
  {
    ThreadScope s(1);
    a = sample_surface(m, 20000, 5, &ca);
  }
  {
    ThreadScope s(2);
    b = sample_surface(m, 20000, 5, &cb);
  }
  CHECK(std::memcmp(a.data(), b.data(), sizeof(float) * std::size_t(a.size())) == 0);
  CHECK(std::memcmp(ca.data(), cb.data(), sizeof(float) * std::size_t(ca.size())) == 0);
  CHECK(!(sample_surface(m, 20000, 6) == a));
}

TEST_CASE("sample_surface rejects a zero-area mesh and a negative count") {
  Mesh m;
  m.V.resize(3, 3);
  m.V << 0, 0, 0, 1, 0, 0, 2, 0, 0;  // collinear
  m.F.resize(1, 3);
  m.F << 0, 1, 2;
  CHECK_THROWS_AS(sample_surface(m, 10, 1), Error);
  CHECK_THROWS_AS(sample_surface(icosphere(1), -1, 1), Error);
  CHECK(sample_surface(icosphere(1), 0, 1).rows() == 0);
}

// ---- closest_surface_points ------------------------------------------------------------------------

TEST_CASE("closest surface points equal brute-force point-triangle distances") {
  const Mesh m = icosphere(2);
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(-1.5, 1.5);
  Tensor<float> P(300, 3);
  for (Eigen::Index i = 0; i < P.size(); ++i) P.data()[i] = float(u(rng));
  const auto cp = closest_surface_points(m, P);
  for (Eigen::Index i = 0; i < P.rows(); ++i) {
    const V3 p = P.row(i).cast<double>().transpose();
    double best = INFINITY;
    for (Eigen::Index f = 0; f < m.F.rows(); ++f)
      best = std::min(best, tri_dist2(p, vrow(m, m.F(f, 0)), vrow(m, m.F(f, 1)), vrow(m, m.F(f, 2))));
    const SurfacePoint& s = cp[std::size_t(i)];
    CHECK(double(s.d2) == doctest::Approx(best).epsilon(1e-5));
    // The reported point is where the distance is measured.
    V3 q = V3::Zero();
    for (int k = 0; k < 3; ++k) q += double(s.bary[k]) * vrow(m, m.F(s.face, k));
    CHECK((q - p).squaredNorm() == doctest::Approx(best).epsilon(1e-4));
    CHECK(!s.on_boundary);  // a closed sphere has no boundary
  }
}

// ---- classify_edit ---------------------------------------------------------------------------------

TEST_CASE("classify_edit: shuffled vertices and faces of the same mesh read as all unchanged") {
  const Mesh src = icosphere(3);
  std::vector<int> perm(std::size_t(src.V.rows()));
  std::iota(perm.begin(), perm.end(), 0);
  std::mt19937_64 rng(5);
  std::shuffle(perm.begin(), perm.end(), rng);
  Mesh tgt = take_vertices(src, perm);
  // Reverse the face order and rotate each face's indices (same orientation), as exporters may.
  FaceMat F = tgt.F.colwise().reverse();
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const std::int32_t a = F(f, 0), b = F(f, 1), c = F(f, 2);
    F.row(f) << b, c, a;
  }
  tgt.F = F;
  // File round-off: 1e-7 jitter.
  std::uniform_real_distribution<double> jit(-1e-7, 1e-7);
  for (Eigen::Index i = 0; i < tgt.V.size(); ++i) tgt.V.data()[i] += float(jit(rng));
  const EditDiff d = classify_edit(src, tgt);
  CHECK(d.unchanged == tgt.V.rows());
  CHECK(d.moved == 0);
  CHECK(d.added == 0);
  CHECK(d.source_unchanged == src.V.rows());
  CHECK(d.removed == 0);
  CHECK(d.colors_compared);
  CHECK(d.n_painted == 0);
  CHECK(d.empty());
  CHECK(d.summary().find("no edit detected") != std::string::npos);
}

TEST_CASE("classify_edit: a bump of 30 vertices pushed outward reads as those 30 moved, the rest unchanged") {
  const Mesh src = icosphere(3);
  const V3 dir = V3(1, 0.3, 0.2).normalized();
  std::vector<int> order(std::size_t(src.V.rows()));
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) { return vrow(src, a).dot(dir) > vrow(src, b).dot(dir); });
  const std::set<int> bump(order.begin(), order.begin() + 30);
  const double h = mean_edge_length(src);
  Mesh tgt = src;
  for (int i : bump) tgt.V.row(i) *= float(1 + 1.5 * h);  // radially out by 1.5 mean edges
  const EditDiff d = classify_edit(src, tgt);
  for (Eigen::Index i = 0; i < tgt.V.rows(); ++i) {
    INFO("vertex " << i);
    CHECK(d.target[std::size_t(i)] == (bump.count(int(i)) ? TargetLabel::Moved : TargetLabel::Unchanged));
  }
  CHECK(d.moved == 30);
  CHECK(d.added == 0);
  CHECK(d.removed == 0);
  CHECK(d.source_moved > 0);
  for (Eigen::Index i = 0; i < src.V.rows(); ++i)
    if (d.source[std::size_t(i)] != SourceLabel::Unchanged) CHECK(bump.count(int(i)) == 1);
  CHECK(d.n_painted == 0);
  // The edited region holds the bump and nothing of the far side.
  CHECK(d.region.contains(tgt.V.row(order[0]).transpose()));
  CHECK(!d.region.contains(Eigen::Vector3f(-dir.cast<float>())));
  CHECK(d.summary().find("30 moved") != std::string::npos);
}

TEST_CASE("classify_edit: a separate small cube added next to the surface reads as its 8 vertices added") {
  const Mesh src = icosphere(3);
  const double h = mean_edge_length(src);
  // Gap to the sphere of one mean edge: within the move radius, so only its being a new piece marks it added.
  const Mesh tgt = concat(src, cube(V3(1 + h + 0.1, 0, 0), 0.2));
  const EditDiff d = classify_edit(src, tgt);
  CHECK(d.added == 8);
  CHECK(d.moved == 0);
  CHECK(d.unchanged == src.V.rows());
  for (Eigen::Index i = src.V.rows(); i < tgt.V.rows(); ++i) CHECK(d.target[std::size_t(i)] == TargetLabel::Added);
  CHECK(d.removed == 0);
  CHECK(d.source_unchanged == src.V.rows());
  CHECK(d.n_painted == 0);  // added vertices carry new colours, not paint
  CHECK(d.region.min().x() > 1.0f);
  CHECK(d.summary().find("8 added") != std::string::npos);
}

TEST_CASE("classify_edit: a deleted cap reads as exactly its source vertices removed") {
  const Mesh src = icosphere(3);
  std::vector<int> keep;
  for (Eigen::Index i = 0; i < src.V.rows(); ++i)
    if (src.V(i, 2) <= 0.7f) keep.push_back(int(i));
  Mesh tgt = take_vertices(src, keep);
  const EditDiff d = classify_edit(src, tgt);
  std::int64_t expect = 0;
  for (Eigen::Index i = 0; i < src.V.rows(); ++i) {
    const bool gone = src.V(i, 2) > 0.7f;
    expect += gone;
    INFO("source vertex " << i << " z " << src.V(i, 2));
    CHECK(d.source[std::size_t(i)] == (gone ? SourceLabel::Removed : SourceLabel::Unchanged));
  }
  REQUIRE(expect > 20);
  CHECK(d.removed == expect);
  CHECK(d.source_moved == 0);
  CHECK(d.unchanged == tgt.V.rows());
  CHECK(d.moved + d.added == 0);
  CHECK(d.region.min().z() > 0.69f);
  CHECK(d.summary().find(std::to_string(expect) + " removed") != std::string::npos);
}

TEST_CASE("classify_edit: painted patch reads as exactly those vertices painted") {
  const Mesh src = icosphere(3);
  Mesh tgt = src;
  std::set<int> patch;
  for (Eigen::Index i = 0; i < src.V.rows(); ++i)
    if (src.V(i, 1) > 0.8f) {
      patch.insert(int(i));
      tgt.C.row(i) << 1.f, 0.f, 0.f, 1.f;
    }
  REQUIRE(patch.size() > 10);
  // Shuffle too, so that painted is found by position.
  std::vector<int> perm(std::size_t(src.V.rows()));
  std::iota(perm.begin(), perm.end(), 0);
  std::mt19937_64 rng(9);
  std::shuffle(perm.begin(), perm.end(), rng);
  tgt = take_vertices(tgt, perm);
  const EditDiff d = classify_edit(src, tgt);
  CHECK(d.unchanged == tgt.V.rows());
  CHECK(d.n_painted == std::int64_t(patch.size()));
  for (std::size_t i = 0; i < perm.size(); ++i) CHECK(bool(d.painted[i]) == bool(patch.count(perm[i])));
  CHECK(d.region.min().y() > 0.79f);
  CHECK(d.summary().find(std::to_string(patch.size()) + " painted") != std::string::npos);
  // A faint tint below the colour threshold is not paint.
  Mesh faint = src;
  faint.C.col(0).array() += 0.03f;
  CHECK(classify_edit(src, faint).n_painted == 0);
}

TEST_CASE("classify_edit: a re-triangulated (subdivided) unchanged surface reads as all unchanged") {
  const Mesh src = icosphere(3);
  SUBCASE("flat midpoint subdivision, colours interpolated") {
    const Mesh tgt = subdivide(src, 0);
    const EditDiff d = classify_edit(src, tgt);
    CHECK(d.unchanged == tgt.V.rows());
    CHECK(d.source_unchanged == src.V.rows());
    CHECK(d.n_painted == 0);
    CHECK(d.empty());
  }
  SUBCASE("a finer icosphere of the same sphere (new vertices off the old facets)") {
    Mesh tgt = icosphere(4);
    const EditDiff d = classify_edit(src, tgt);
    CHECK(d.unchanged == tgt.V.rows());
    CHECK(d.source_unchanged == src.V.rows());
    CHECK(d.n_painted == 0);
    // ...while a vertex-based match would not have called it unchanged: new vertices are far from old ones.
    CHECK(d.tol < 0.3 * d.mean_edge);
  }
}

TEST_CASE("classify_edit: summary reports the counts and the thresholds; bad meshes are refused") {
  const Mesh src = icosphere(2);
  Mesh tgt = concat(src, cube(V3(3, 0, 0), 0.5));
  const EditDiff d = classify_edit(src, tgt);
  const std::string s = d.summary();
  CHECK(s.find("target: " + std::to_string(tgt.V.rows()) + " vertices: " + std::to_string(src.V.rows()) +
               " unchanged, 0 moved, 8 added") != std::string::npos);
  CHECK(s.find("source: " + std::to_string(src.V.rows()) + " vertices") != std::string::npos);
  CHECK(s.find("0 removed") != std::string::npos);
  CHECK(s.find("edited region bbox") != std::string::npos);
  CHECK(s.find("tol") != std::string::npos);
  CHECK(d.tol == doctest::Approx(0.1 * mean_edge_length(src)));
  CHECK(d.move_radius == doctest::Approx(10 * mean_edge_length(src)));
  EditMatchOptions o;
  o.tol = 0.5;
  o.move_radius = 0.25;  // raised to tol
  const EditDiff d2 = classify_edit(src, tgt, o);
  CHECK(d2.tol == 0.5);
  CHECK(d2.move_radius == 0.5);
  // Colourless target: not compared, said so.
  Mesh nc = src;
  nc.C.resize(0, 4);
  CHECK(!classify_edit(src, nc).colors_compared);
  CHECK(classify_edit(src, nc).summary().find("not compared") != std::string::npos);
  Mesh empty;
  CHECK_THROWS_AS(classify_edit(src, empty), Error);
  Mesh bad = src;
  bad.V(3, 1) = std::nanf("");
  CHECK_THROWS_AS(classify_edit(src, bad), Error);
}

}  // namespace test_edit_match
