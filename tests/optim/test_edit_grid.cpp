// The edit grid (dense surface samples, the edited region first, a node budget) and dense colour vertices.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <set>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/topology.hpp>
#include <mneu/octree/octree.hpp>
#include <mneu/octree/octree_tets.hpp>
#include <mneu/optim/edit_grid.hpp>

namespace test_edit_grid {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Index;

namespace {

constexpr float kR = 0.5f;

// The sphere |x| = r, optionally with a bump of height `bump` around +x (within 30 degrees), by marching
// tets on an n^3 grid over [-0.8, 0.8]^3.
float bumpy_sdf(const Eigen::Vector3f& p, float bump) {
  const float r = p.norm(), c = r > 0 ? p.x() / r : 0.f;
  const float w = c > std::cos(0.52f) ? (c - std::cos(0.52f)) / (1 - std::cos(0.52f)) : 0.f;
  return r - (kR + bump * w * w);
}

Mesh sphere_mesh(int n, float bump = 0) {
  const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-0.8f), Eigen::Vector3f::Constant(0.8f));
  std::vector<float> v(std::size_t(g.num_nodes()));
  for (int64_t i = 0; i < g.num_nodes(); ++i) v[std::size_t(i)] = bumpy_sdf(g.node(i), bump);
  const auto r = marching_tets(g, v.data(), 0.f);
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  return m;
}

std::vector<float> sdf_at(const TetMesh& tm, float bump) {
  std::vector<float> v(std::size_t(tm.nodes.rows()));
  for (Index i = 0; i < tm.nodes.rows(); ++i) v[std::size_t(i)] = bumpy_sdf(tm.nodes.row(i).transpose(), bump);
  return v;
}

// Levels of the tets the surface of `bump` crosses, split by whether the tet's first node lies within
// `radius` of a point of `near` (all in `far` when near is empty).
struct CrossingLevels {
  std::set<int> near, far;
};
CrossingLevels crossing_levels(const optim::EditGrid& g, float bump, const Tensorf& near, float radius) {
  const std::vector<float> v = sdf_at(g.tm, bump);
  CrossingLevels out;
  for (Index t = 0; t < g.tm.tets.rows(); ++t) {
    bool in = false, outside = false;
    for (int q = 0; q < 4; ++q) (v[std::size_t(g.tm.tets(t, q))] > 0 ? outside : in) = true;
    if (!(in && outside)) continue;
    const Eigen::RowVector3f p = g.tm.nodes.row(g.tm.tets(t, 0));
    bool close = false;
    for (Index i = 0; i < near.rows() && !close; ++i) close = (near.row(i) - p).norm() < radius;
    (close ? out.near : out.far).insert(g.tet_level[std::size_t(t)]);

  }
  return out;
}

optim::EditGridOptions no_budget() {
  optim::EditGridOptions o;
  o.max_nodes = 0;
  return o;
}

}  // namespace

TEST_CASE("edit grid: depth L is reached on the whole surface whatever the mesh resolution") {
  const int L = 6;
  const Mesh coarse = sphere_mesh(14), fine = sphere_mesh(60);
  REQUIRE(fine.V.rows() > 15 * coarse.V.rows());
  const Tensorf none(0, 3);
  const optim::EditGrid gc = optim::edit_grid(coarse, coarse, none, L, no_budget());
  const optim::EditGrid gf = optim::edit_grid(fine, fine, none, L, no_budget());
  for (const optim::EditGrid* g : {&gc, &gf}) {
    CHECK(g->rest_depth == L);
    CHECK(g->region_samples == 0);
    CHECK(crossing_levels(*g, 0, none, 0).far == std::set<int>{L});
  }
  MESSAGE("nodes: " << coarse.V.rows() << "-vertex mesh " << gc.stats.nodes << ", " << fine.V.rows() << "-vertex mesh "
                    << gf.stats.nodes);
  CHECK(std::abs(double(gc.stats.nodes) - double(gf.stats.nodes)) < 0.1 * double(gf.stats.nodes));
  // The paper's vertex rule on the coarse mesh does not get there (what the samples are for).
  const Octree ov = Octree::build({&coarse.V}, {.max_depth = L, .min_points = 8, .band = 1},
                                  Eigen::Vector3d::Constant(-1), 2);
  std::vector<int32_t> tl;
  const TetMesh tv = octree_tets(ov, nullptr, &tl);
  const std::vector<float> v = sdf_at(tv, 0);
  int64_t shallow = 0;
  for (Index t = 0; t < tv.tets.rows(); ++t) {
    bool in = false, out = false;
    for (int q = 0; q < 4; ++q) (v[std::size_t(tv.tets(t, q))] > 0 ? out : in) = true;
    shallow += in && out && ov.leaves()[std::size_t(tl[std::size_t(t)])].level < L;
  }
  CHECK(shallow > 0);
}

TEST_CASE("edit grid: the edited region keeps depth L, the rest drops to the deepest depth the budget holds") {
  const int L = 6;
  const float bump = 0.12f;
  const Mesh source = sphere_mesh(40), target = sphere_mesh(40, bump);
  const EditDiff diff = classify_edit(source, target);
  const Tensorf changed = optim::changed_points(source, target, diff);
  REQUIRE(changed.rows() > 0);
  const optim::EditGrid full = optim::edit_grid(source, target, changed, L, no_budget());
  CHECK(full.rest_depth == L);
  CHECK(full.region_samples > 0);
  optim::EditGridOptions o;
  o.max_nodes = full.stats.nodes - 1;
  const optim::EditGrid g = optim::edit_grid(source, target, changed, L, o);
  MESSAGE("nodes " << full.stats.nodes << " at full depth, " << g.stats.nodes << " within the budget (rest depth "
                   << g.rest_depth << "), margin " << g.region_margin);
  CHECK(g.rest_depth == L - 1);
  CHECK_FALSE(g.over_budget);
  CHECK(g.stats.nodes <= o.max_nodes);
  REQUIRE(g.tried_nodes.size() == 2);
  CHECK(g.tried_nodes[0] == full.stats.nodes);
  // Near the changed vertices the target's surface crosses only full-depth tets; far from them, the
  // source's surface crosses only tets of the rest depth. In between: region faces reach a face length
  // past the margin, the band one cell further, and the level-(L-1) cells split for them (0.11 across) a
  // cell diagonal further still: the 2:1 transitions lie within 3 margins.
  const CrossingLevels t = crossing_levels(g, bump, changed, 0.5f * g.region_margin);
  CHECK(t.near == std::set<int>{L});
  const CrossingLevels s = crossing_levels(g, 0, changed, 3 * g.region_margin);
  CHECK(s.far == std::set<int>{L - 1});
  // A budget below the edited region alone: the region keeps depth L, the rest drops to the root.
  o.max_nodes = 1000;
  const optim::EditGrid tight = optim::edit_grid(source, target, changed, L, o);
  CHECK(tight.over_budget);
  CHECK(tight.rest_depth == 0);
  CHECK(crossing_levels(tight, bump, changed, 0.5f * tight.region_margin).near == std::set<int>{L});
}

TEST_CASE("edit grid: the unchanged surface is sampled once, from the source") {
  const Mesh source = sphere_mesh(40), retri = sphere_mesh(36);  // the same surface, other triangles
  const optim::EditGrid a = optim::edit_grid(source, source, 5, no_budget());
  const optim::EditGrid b = optim::edit_grid(source, retri, 5, no_budget());
  CHECK(a.region_samples == 0);
  CHECK(b.region_samples == 0);  // nothing of the target is sampled: it lies on the source
  CHECK(a.rest_samples == b.rest_samples);
  CHECK(a.stats.nodes == b.stats.nodes);
  const double h = 2.0 / 32, area = mesh_area(source);
  CHECK(double(a.rest_samples) == doctest::Approx(std::ceil(4 * area / (h * h))));
  CHECK(a.cell == float(h));
  // No source at all: the target's surface refines it, as the source's would.
  const optim::EditGrid c = optim::edit_grid(Mesh{}, source, 5, no_budget());
  CHECK(c.stats.nodes == a.stats.nodes);
  CHECK(c.rest_samples == a.rest_samples);
}

TEST_CASE("edit grid: the same bytes with 1 and 2 threads; bad options are Errors") {
  const Mesh source = sphere_mesh(30), target = sphere_mesh(30, 0.1f);
  optim::EditGridOptions o;
  o.max_nodes = 20000;
  auto run = [&](int threads) {
    ThreadScope scope(threads);
    return optim::edit_grid(source, target, 6, o);
  };
  const optim::EditGrid a = run(1), b = run(2);
  REQUIRE(a.tm.nodes.rows() == b.tm.nodes.rows());
  REQUIRE(a.tm.tets.rows() == b.tm.tets.rows());
  CHECK(std::memcmp(a.tm.nodes.data(), b.tm.nodes.data(), sizeof(float) * std::size_t(a.tm.nodes.size())) == 0);
  CHECK(std::memcmp(a.tm.tets.data(), b.tm.tets.data(), sizeof(int32_t) * std::size_t(a.tm.tets.size())) == 0);
  CHECK(a.tet_level == b.tet_level);
  const Tensorf none(0, 3);
  CHECK_THROWS_AS(optim::edit_grid(source, target, none, 0, o), Error);
  CHECK_THROWS_AS(optim::edit_grid(source, target, none, kOctreeMaxDepth + 1, o), Error);
  optim::EditGridOptions bad = o;
  bad.samples_per_cell = 0;
  CHECK_THROWS_AS(optim::edit_grid(source, target, none, 4, bad), Error);
  bad = o;
  bad.max_nodes = -1;
  CHECK_THROWS_AS(optim::edit_grid(source, target, none, 4, bad), Error);
  bad = o;
  bad.max_samples = 1000;
  CHECK_THROWS_WITH_AS(optim::edit_grid(source, target, none, 6, bad), doctest::Contains("max_samples"), Error);
  bad = o;
  bad.root_size = 0.5f;  // the sphere of radius 0.5 sticks out of [-0.25, 0.25]^3
  CHECK_THROWS_AS(optim::edit_grid(source, target, none, 4, bad), Error);
}

TEST_CASE("dense colour vertices: many more supervised vertices in the painted region, colours from the target") {
  NeusModel model(ModelConfig::small(), 2);  // geometric initialisation: a sphere of radius ~0.5
  // Source and target: the model's surface on a coarse grid; the target paints a cap red.
  const RegularGrid grid = make_grid(16, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const std::vector<float> gv = evaluate_grid(model, grid);
  const auto r = marching_tets(grid, gv.data(), 0.f);
  Mesh source;
  source.V = r.V;
  source.F = r.F;
  source.C = Tensorf::Constant(source.V.rows(), 4, 0.5f);
  Mesh target = source;
  std::vector<std::uint8_t> flags(std::size_t(target.V.rows()), 0);
  for (Index i = 0; i < target.V.rows(); ++i)
    if (target.V(i, 2) > 0.2f) {
      flags[std::size_t(i)] = 1;
      target.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
    }
  const std::int64_t n_flagged = std::count(flags.begin(), flags.end(), 1);
  REQUIRE(n_flagged > 3);
  optim::EditGridOptions o;
  o.max_nodes = 60000;
  const optim::DenseColourVertices d = optim::dense_colour_vertices(model, source, target, flags, 6, o);
  const std::int64_t n_painted = std::count(d.painted.begin(), d.painted.end(), 1);
  MESSAGE(n_flagged << " painted target vertices; " << d.mesh.V.rows() << " dense vertices, " << n_painted
                    << " painted; grid " << d.grid_nodes << " nodes, rest depth " << d.rest_depth);
  CHECK(n_painted > 10 * n_flagged);
  REQUIRE(d.mesh.V.rows() == Index(d.painted.size()));
  validate_mesh(d.mesh, "dense colour mesh");
  CHECK(d.mesh.C.rows() == d.mesh.V.rows());
  // Every dense vertex lies near the painted cap; the painted ones carry (close to) its red, the field's
  // surface within a cell of the target's.
  const std::vector<SurfacePoint> cp = closest_surface_points(target, d.mesh.V);
  for (Index i = 0; i < d.mesh.V.rows(); ++i) {
    CHECK(d.mesh.V(i, 2) > 0.2f - 3 * 2.f / 16);
    CHECK(cp[std::size_t(i)].d2 < (2.f / 16) * (2.f / 16));
    if (d.mesh.V(i, 2) > 0.45f) {  // all of the closest target face is painted (tet edges < 0.23)
      CHECK(d.painted[std::size_t(i)] == 1);
      CHECK(d.mesh.C(i, 0) == doctest::Approx(0.9f).epsilon(1e-4));
      CHECK(d.mesh.C(i, 1) == doctest::Approx(0.1f).epsilon(1e-4));
    }
  }
  // Appended to the target: the colour step's supervision, the target's own vertices first.
  Mesh sup = target;
  std::vector<std::uint8_t> sup_flags = flags;
  optim::append_dense_vertices(sup, sup_flags, d);
  CHECK(sup.V.rows() == target.V.rows() + d.mesh.V.rows());
  CHECK(sup_flags.size() == std::size_t(sup.V.rows()));
  validate_mesh(sup, "supervision mesh");
  CHECK((sup.V.topRows(target.V.rows()).array() == target.V.array()).all());
  // Nothing flagged: nothing dense.
  const std::vector<std::uint8_t> none(flags.size(), 0);
  CHECK(optim::dense_colour_vertices(model, source, target, none, 6, o).mesh.V.rows() == 0);
  Mesh grey = target;
  grey.C.resize(0, 4);
  CHECK_THROWS_AS(optim::dense_colour_vertices(model, source, grey, flags, 6, o), Error);
}

}  // namespace test_edit_grid

namespace test_edit_grid {

TEST_CASE("transfer_targets: the closest target point's colour, the flag of its nearest corner, none beyond the distance") {
  // One triangle in z = 0: corners red, green, blue; flags 0, 1, 2.
  Mesh target;
  target.V.resize(3, 3);
  target.V << 0, 0, 0, 1, 0, 0, 0, 1, 0;
  target.F.resize(1, 3);
  target.F << 0, 1, 2;
  target.C.resize(3, 4);
  target.C << 1, 0, 0, 1, 0, 1, 0, 1, 0, 0, 1, 1;
  const std::vector<std::uint8_t> flags{0, 1, 2};
  Tensorf V(5, 3);
  V << 0.1f, 0.1f, 0.05f,   // nearest corner 0: bary (0.8, 0.1, 0.1)
      0.7f, 0.2f, -0.05f,   // corner 1: bary (0.1, 0.7, 0.2)
      0.1f, 0.6f, 0.1f,     // corner 2: bary (0.3, 0.1, 0.6)
      0.5f, 0.f, 0.f,       // on the edge 0-1, bary (0.5, 0.5, 0): the first of the tied corners
      0.1f, 0.7f, 0.5f;     // above corner 2, farther than 0.3 from the triangle
  const optim::TransferredTargets t = optim::transfer_targets(target, flags, V, 0.3f);
  REQUIRE(t.colours.rows() == 5);
  const float expect_c[5][4] = {{0.8f, 0.1f, 0.1f, 1}, {0.1f, 0.7f, 0.2f, 1}, {0.3f, 0.1f, 0.6f, 1}, {0.5f, 0.5f, 0, 1},
                                {0.2f, 0.1f, 0.7f, 1}};
  const std::uint8_t expect_f[5] = {0, 1, 2, 0, 0};
  for (int i = 0; i < 5; ++i) {
    CAPTURE(i);
    for (int ch = 0; ch < 4; ++ch) CHECK(t.colours(i, ch) == doctest::Approx(expect_c[i][ch]).epsilon(1e-5));
    CHECK(int(t.flags[std::size_t(i)]) == int(expect_f[i]));
  }
  // Without the distance limit the far point takes corner 2's flag.
  CHECK(optim::transfer_targets(target, flags, V, 1.f).flags[4] == 2);
  // A target without colours, or flags of the wrong length: a clear error.
  Mesh plain = target;
  plain.C.resize(0, 4);
  CHECK_THROWS_AS(optim::transfer_targets(plain, flags, V, 1.f), Error);
  CHECK_THROWS_AS(optim::transfer_targets(target, {0, 1}, V, 1.f), Error);
}

}  // namespace test_edit_grid
