#include <doctest/doctest.h>

#include <cmath>
#include <set>
#include <tuple>

#include <mneu/mesh/cleanup.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_cleanup {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {
// Marching tets on an analytic SDF over [-1,1]^3 at n nodes per axis.
template <class F>
Mesh extract(const F& sdf, int n = 48) {
  const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  std::vector<float> v(std::size_t(g.num_nodes()));
  for (std::int64_t i = 0; i < g.num_nodes(); ++i) v[std::size_t(i)] = sdf(g.node(i));
  const MarchingTetsResult r = marching_tets(g, v.data(), 0.f);
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  return m;
}
float object(const Eigen::Vector3f& p) { return (p - Eigen::Vector3f(-0.2f, 0.f, 0.f)).norm() - 0.5f; }
float floater(const Eigen::Vector3f& p) { return (p - Eigen::Vector3f(0.7f, 0.6f, 0.6f)).norm() - 0.12f; }
float scene(const Eigen::Vector3f& p) { return std::min(object(p), floater(p)); }

std::set<std::tuple<float, float, float>> vertex_set(const Mesh& m) {
  std::set<std::tuple<float, float, float>> s;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) s.insert({m.V(i, 0), m.V(i, 1), m.V(i, 2)});
  return s;
}
}  // namespace

TEST_CASE("clean-up removes a planted floater and keeps the object watertight, as if the floater had never been") {
  Mesh m = extract(scene);
  const Mesh alone = extract(object);
  REQUIRE(topology_report(m.V, m.F).components == 2);
  SUBCASE("keep largest") {
    CleanupOptions o;
    o.keep_largest = true;
    const CleanupReport r = cleanup_mesh(m, o);
    CHECK(r.components_before == 2);
    CHECK(r.components_after == 1);
    CHECK(r.removed_by_largest == 1);
  }
  SUBCASE("min component") {
    CleanupOptions o;
    o.min_faces = alone.F.rows() / 2;  // the floater has far fewer faces than this
    const CleanupReport r = cleanup_mesh(m, o);
    CHECK(r.removed_by_size == 1);
  }
  SUBCASE("crop around the object, cutting through it") {
    CleanupOptions o;
    o.crop = CropBox{Eigen::Vector3d(-0.3, -0.1, -0.1), Eigen::Vector3d(0.5, 0.1, 0.1)};  // half inside the object
    const CleanupReport r = cleanup_mesh(m, o);
    CHECK(r.removed_by_crop == 1);
  }
  const TopologyReport t = topology_report(m.V, m.F);
  CHECK(t.components == 1);
  CHECK(t.watertight);
  CHECK(t.euler == 2);
  CHECK(t.unreferenced_vertices == 0);
  // Exactly the object's own extraction: the same faces count and the same vertex positions.
  CHECK(m.F.rows() == alone.F.rows());
  CHECK(vertex_set(m) == vertex_set(alone));
}

TEST_CASE("clean-up carries colours and per-vertex scalars with their vertices") {
  Mesh m = extract(scene, 40);
  const Eigen::Index nv = m.V.rows();
  m.C.resize(nv, 4);
  std::vector<float> sx(static_cast<std::size_t>(nv));
  for (Eigen::Index i = 0; i < nv; ++i) {
    m.C.row(i) << 0.5f + 0.5f * m.V(i, 0), 0.5f + 0.5f * m.V(i, 1), 0.5f + 0.5f * m.V(i, 2), 1.f;
    sx[std::size_t(i)] = 3.f * m.V(i, 0) - m.V(i, 2);
  }
  m.scalars.push_back({"views", sx});
  m.comments.push_back("kept comment");
  CleanupOptions o;
  o.crop = CropBox{Eigen::Vector3d(0.5, 0.5, 0.5), Eigen::Vector3d(1, 1, 1)};  // only the floater
  const CleanupReport r = cleanup_mesh(m, o);
  CHECK(r.components_after == 1);
  REQUIRE(m.C.rows() == m.V.rows());
  REQUIRE(m.scalars[0].second.size() == std::size_t(m.V.rows()));
  CHECK(m.V.rows() < nv);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    CHECK(std::abs(floater(m.V.row(i).transpose())) < 0.02f);  // a vertex of the floater
    CHECK(m.C(i, 0) == 0.5f + 0.5f * m.V(i, 0));
    CHECK(m.C(i, 2) == 0.5f + 0.5f * m.V(i, 2));
    CHECK(m.scalars[0].second[std::size_t(i)] == 3.f * m.V(i, 0) - m.V(i, 2));
  }
  CHECK(m.comments.back() == "kept comment");
  CHECK(topology_report(m.V, m.F).watertight);
}

TEST_CASE("the crop box is tested in the frame of crop_transform") {
  Mesh m = extract(scene, 40);
  CleanupOptions o;
  // Frame: x' = x + 10. The floater at x ~ 0.7 lies at x' ~ 10.7.
  o.crop_transform(0, 3) = 10.0;
  o.crop = CropBox{Eigen::Vector3d(10.5, 0.4, 0.4), Eigen::Vector3d(11, 1, 1)};
  cleanup_mesh(m, o);
  CHECK(topology_report(m.V, m.F).components == 1);
  CHECK(m.V.col(0).minCoeff() > 0.5f);
}

TEST_CASE("clean-up rejects an empty or inverted crop box and may leave nothing") {
  Mesh m = extract(scene, 32);
  CleanupOptions o;
  o.crop = CropBox{Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 1)};
  CHECK_THROWS_WITH(cleanup_mesh(m, o), doctest::Contains("empty"));
  o.crop = CropBox{Eigen::Vector3d(0, 0, 1), Eigen::Vector3d(1, 1, 0)};
  CHECK_THROWS_WITH(cleanup_mesh(m, o), doctest::Contains("axis z"));
  CHECK(topology_report(m.V, m.F).components == 2);  // untouched by the failed calls
  CleanupOptions all;
  all.min_faces = m.F.rows() + 1;
  const CleanupReport r = cleanup_mesh(m, all);
  CHECK(r.components_after == 0);
  CHECK(m.F.rows() == 0);
  CHECK(m.V.rows() == 0);
}

}  // namespace test_cleanup
