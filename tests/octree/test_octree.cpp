// Octree (paper Sec. 3.4): K rule, surface band, 2:1 balance, conforming tets, crack-free extraction.
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <vector>

#include <Eigen/Dense>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/topology.hpp>
#include <mneu/octree/octree.hpp>
#include <mneu/octree/octree_tets.hpp>

namespace test_octree {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

constexpr double kR = 0.5;

// n points of the Fibonacci lattice on the sphere of radius r, those with keep(unit direction) only.
Tensor<float> sphere_points(int n, double r = kR, const std::function<bool(const Eigen::Vector3d&)>& keep = {}) {
  std::vector<Eigen::Vector3d> pts;
  const double golden = M_PI * (3 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double z = 1 - 2 * (i + 0.5) / n, rho = std::sqrt(1 - z * z), t = golden * i;
    const Eigen::Vector3d d(rho * std::cos(t), rho * std::sin(t), z);
    if (!keep || keep(d)) pts.push_back(r * d);
  }
  Tensor<float> P(int64_t(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) P.row(int64_t(i)) = pts[i].transpose().cast<float>();
  return P;
}

std::vector<float> sphere_sdf(const TetMesh& tm) {
  std::vector<float> v(std::size_t(tm.nodes.rows()));
  for (int64_t i = 0; i < tm.nodes.rows(); ++i) v[std::size_t(i)] = float(tm.nodes.row(i).cast<double>().norm() - kR);
  return v;
}

// Node positions back on the exact lattice of half voxels.
std::vector<std::array<int64_t, 3>> lattice(const Octree& o, const TetMesh& tm) {
  const double step = o.root_size() / double(int64_t(2) << o.max_depth());
  std::vector<std::array<int64_t, 3>> q(std::size_t(tm.nodes.rows()));
  for (int64_t i = 0; i < tm.nodes.rows(); ++i)
    for (int a = 0; a < 3; ++a) q[std::size_t(i)][std::size_t(a)] = std::llround((double(tm.nodes(i, a)) - o.root_min()[a]) / step);
  return q;
}

// Level of the leaf containing each voxel, painted from the leaf list; -1 where no leaf, -2 where two.
std::vector<int> paint(const Octree& o) {
  const int L = o.max_depth();
  const int64_t n = int64_t(1) << L;
  std::vector<int> lev(std::size_t(n * n * n), -1);
  for (const OctreeCell& c : o.leaves()) {
    const int64_t s = int64_t(1) << (L - c.level);
    for (int64_t x = c.x * s; x < (c.x + 1) * s; ++x)
      for (int64_t y = c.y * s; y < (c.y + 1) * s; ++y)
        for (int64_t z = c.z * s; z < (c.z + 1) * s; ++z) {
          int& v = lev[std::size_t((x * n + y) * n + z)];
          v = v == -1 ? c.level : -2;
        }
  }
  return lev;
}

// The 18 face and edge neighbour offsets.
std::vector<std::array<int, 3>> offsets18() {
  std::vector<std::array<int, 3>> d;
  for (int dx = -1; dx <= 1; ++dx)
    for (int dy = -1; dy <= 1; ++dy)
      for (int dz = -1; dz <= 1; ++dz) {
        const int nz = (dx != 0) + (dy != 0) + (dz != 0);
        if (nz == 1 || nz == 2) d.push_back({dx, dy, dz});
      }
  return d;
}

// Largest |level difference| between face- or edge-adjacent voxels (= adjacent leaves).
int max_level_jump(const Octree& o) {
  const std::vector<int> lev = paint(o);
  const int64_t n = int64_t(1) << o.max_depth();
  int jump = 0;
  for (int64_t x = 0; x < n; ++x)
    for (int64_t y = 0; y < n; ++y)
      for (int64_t z = 0; z < n; ++z)
        for (const auto& d : offsets18()) {
          const int64_t X = x + d[0], Y = y + d[1], Z = z + d[2];
          if (X < 0 || Y < 0 || Z < 0 || X >= n || Y >= n || Z >= n) continue;
          jump = std::max(jump, std::abs(lev[std::size_t((x * n + y) * n + z)] - lev[std::size_t((X * n + Y) * n + Z)]));
        }
  return jump;
}

struct Extraction {
  MarchingTetsResult r;
  TopologyReport topo;
  double max_edge = 0;      // longest node-to-node edge carrying a vertex
  double worst_excess = 0;  // max over vertices of (radial error - its own bound), <= 0 when all hold
  double max_err = 0;       // max | |p| - r |
  std::set<int> levels;     // levels of the leaves whose tets carry a triangle
};

// Marching tets of |x| - r on the octree grid. Per-vertex bound: |x| - r is convex, so the linear
// interpolant lies above it and a vertex is inside or on the sphere; on an edge of length l at distance
// d from the centre, |f - lerp| <= l^2 / 8 * max f'' and f'' <= 1 / d. The weight clamp moves a vertex by
// up to kWeightClamp * l; float rounding adds ~1e-7.
Extraction extract_sphere(const Octree& o) {
  std::vector<int32_t> tet_leaf;
  const TetMesh tm = octree_tets(o, nullptr, &tet_leaf);
  const std::vector<float> val = sphere_sdf(tm);
  Extraction x;
  x.r = marching_tets(tm, val.data(), 0.f);
  x.topo = topology_report(x.r.V, x.r.F);
  for (int64_t v = 0; v < x.r.V.rows(); ++v) {
    const Eigen::Vector3d a = tm.nodes.row(x.r.edge(v, 0)).cast<double>(), b = tm.nodes.row(x.r.edge(v, 1)).cast<double>();
    const double l = (b - a).norm();
    const double t = std::clamp(-a.dot(b - a) / (l * l), 0.0, 1.0), d = (a + t * (b - a)).norm();
    const double clamp = kWeightClamp * l + 1e-6, inward = l * l / (8 * d) + clamp;
    const double rad = x.r.V.row(v).cast<double>().norm();
    x.max_edge = std::max(x.max_edge, l);
    x.max_err = std::max(x.max_err, std::abs(rad - kR));
    x.worst_excess = std::max({x.worst_excess, (kR - rad) - inward, (rad - kR) - clamp});
  }
  for (int64_t t = 0; t < tm.tets.rows(); ++t) {
    bool in = false, out = false;
    for (int q = 0; q < 4; ++q) (val[std::size_t(tm.tets(t, q))] > 0 ? out : in) = true;
    if (in && out) x.levels.insert(o.leaves()[std::size_t(tet_leaf[std::size_t(t)])].level);
  }
  return x;
}

void check_closed_sphere(const Extraction& x) {
  REQUIRE(x.r.V.rows() > 0);
  CHECK(x.topo.watertight);
  CHECK(x.topo.consistently_oriented);
  CHECK(x.topo.boundary_edges == 0);
  CHECK(x.topo.nonmanifold_edges == 0);
  CHECK(x.topo.duplicate_vertices == 0);
  CHECK(x.topo.zero_area_faces == 0);
  CHECK(x.topo.euler == 2);
  CHECK(x.topo.components == 1);
  CHECK(signed_volume(x.r.V, x.r.F) > 0);  // outward
  CHECK(x.worst_excess <= 0);
}

template <class T>
bool same_bytes(const T& a, const T& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(*a.data()) * std::size_t(a.size())) == 0;
}

// Reference octree by brute force on a voxel level array: K rule by copying points into children
// (a point counts in cells shallower than its depth), band by refining the leaf of every level-d cell
// near a level-d seed to level d, balance by splitting any leaf with a face- or edge-adjacent voxel two
// levels finer until none is left.
struct VoxelPoint {
  Eigen::Vector3i v;  // voxel at level L
  int depth;
};

std::vector<int> reference_levels(const std::vector<VoxelPoint>& pts0, int L, int K, int band) {
  const int64_t n = int64_t(1) << L;
  std::vector<int> lev(std::size_t(n * n * n), 0);
  auto at = [&](int64_t x, int64_t y, int64_t z) -> int& { return lev[std::size_t((x * n + y) * n + z)]; };
  auto split_leaf_of = [&](int64_t x, int64_t y, int64_t z) {  // split the leaf holding voxel (x,y,z)
    const int l = at(x, y, z);
    const int64_t s = int64_t(1) << (L - l);
    const int64_t x0 = x / s * s, y0 = y / s * s, z0 = z / s * s;
    for (int64_t i = x0; i < x0 + s; ++i)
      for (int64_t j = y0; j < y0 + s; ++j)
        for (int64_t k = z0; k < z0 + s; ++k) at(i, j, k) = l + 1;
  };
  std::vector<std::set<std::array<int, 3>>> seeds(std::size_t(L) + 1);  // per level
  std::function<void(int, Eigen::Vector3i, const std::vector<VoxelPoint>&)> grow =
      [&](int l, Eigen::Vector3i c, const std::vector<VoxelPoint>& pts) {
        // Reached at level l >= 1 only through a split parent: its points of depth l make it a seed.
        for (const auto& p : pts)
          if (l >= 1 && p.depth == l) seeds[std::size_t(l)].insert({c[0], c[1], c[2]});
        if (l == L) return;
        int count = 0;
        for (const auto& p : pts) count += p.depth > l;
        if (count < K) return;
        split_leaf_of(int64_t(c[0]) << (L - l), int64_t(c[1]) << (L - l), int64_t(c[2]) << (L - l));
        for (int ch = 0; ch < 8; ++ch) {
          const Eigen::Vector3i cc = 2 * c + Eigen::Vector3i(ch >> 2, (ch >> 1) & 1, ch & 1);
          std::vector<VoxelPoint> sub;
          for (const auto& p : pts)
            if (p.depth > l && (p.v[0] >> (L - l - 1)) == cc[0] && (p.v[1] >> (L - l - 1)) == cc[1] &&
                (p.v[2] >> (L - l - 1)) == cc[2])
              sub.push_back(p);
          grow(l + 1, cc, sub);
        }
      };
  grow(0, Eigen::Vector3i::Zero(), pts0);
  for (int d = 1; d <= L; ++d) {
    const int64_t nd = int64_t(1) << d, s = int64_t(1) << (L - d);
    for (const auto& c : seeds[std::size_t(d)])
      for (int dx = -band; dx <= band; ++dx)
        for (int dy = -band; dy <= band; ++dy)
          for (int dz = -band; dz <= band; ++dz) {
            const int64_t x = c[0] + dx, y = c[1] + dy, z = c[2] + dz;
            if (x < 0 || y < 0 || z < 0 || x >= nd || y >= nd || z >= nd) continue;
            while (at(x * s, y * s, z * s) < d) split_leaf_of(x * s, y * s, z * s);
          }
  }
  for (bool changed = true; changed;) {
    changed = false;
    for (int64_t x = 0; x < n; ++x)
      for (int64_t y = 0; y < n; ++y)
        for (int64_t z = 0; z < n; ++z)
          for (const auto& d : offsets18()) {
            const int64_t X = x + d[0], Y = y + d[1], Z = z + d[2];
            if (X < 0 || Y < 0 || Z < 0 || X >= n || Y >= n || Z >= n) continue;
            if (at(X, Y, Z) > at(x, y, z) + 1) split_leaf_of(x, y, z), changed = true;
          }
  }
  return lev;
}

// Voxels (level L) of the rows of T in o's root, each with the given depth.
void append_voxels(const Octree& o, const Tensor<float>& T, int depth, std::vector<VoxelPoint>& out) {
  const int L = o.max_depth();
  const double inv = double(1 << L) / o.root_size();
  for (int64_t i = 0; i < T.rows(); ++i) {
    Eigen::Vector3i v;
    for (int a = 0; a < 3; ++a) v[a] = std::clamp(int(std::floor((double(T(i, a)) - o.root_min()[a]) * inv)), 0, (1 << L) - 1);
    out.push_back({v, depth});
  }
}

// Five gaussian blobs of different spread and size, split into two sets.
std::pair<Tensor<float>, Tensor<float>> blobs() {
  std::mt19937 rng(11);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<Eigen::Vector3d> pts;
  for (int b = 0; b < 5; ++b) {
    const Eigen::Vector3d c(g(rng) * 0.3, g(rng) * 0.3, g(rng) * 0.3);
    for (int i = 0; i < 300 * (b + 1); ++i) pts.push_back(c + Eigen::Vector3d(g(rng), g(rng), g(rng)) * 0.02 * (b + 1));
  }
  Tensor<float> P1(int64_t(pts.size() / 2), 3), P2(int64_t(pts.size() - pts.size() / 2), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    Tensor<float>& T = i < pts.size() / 2 ? P1 : P2;
    T.row(int64_t(i < pts.size() / 2 ? i : i - pts.size() / 2)) = pts[i].transpose().cast<float>();
  }
  return {P1, P2};
}

}  // namespace

TEST_CASE("octree grid extraction of a sphere is watertight, genus 0 and within 0.75 h^2/(r - sqrt3 h) of it") {
  // 50k points at L = 6, 200k at L = 7: enough that the K rule (K = 8) reaches depth L all along the
  // surface, so every crossing tet is in a full-depth leaf (edges <= sqrt(3) h) and the bound of the
  // regular grid holds with h the finest cell size: r - |p| <= 3 h^2 / (8 (r - sqrt(3) h)) + clamp.
  for (const auto& LN : {std::pair{6, 50000}, std::pair{7, 200000}}) {
    const int L = LN.first, N = LN.second;  // named copies: CAPTURE cannot capture a binding in C++17
    CAPTURE(L);
    const Tensor<float> P = sphere_points(N);
    const Octree o = Octree::build({&P}, {.max_depth = L, .min_points = 8, .band = 1});
    const Extraction x = extract_sphere(o);
    check_closed_sphere(x);
    const double h = o.cell_size(L), tol = 3 * h * h / (8 * (kR - std::sqrt(3.0) * h)) + kWeightClamp * std::sqrt(3.0) * h + 1e-6;
    MESSAGE("L = " << L << ", " << N << " points: max | |p| - r | = " << x.max_err << " = " << x.max_err / h
                   << " h (tolerance " << tol / h << " h), crossing leaves at levels " << *x.levels.begin() << ".."
                   << *x.levels.rbegin());
    CHECK(x.max_edge <= std::sqrt(3.0) * h * (1 + 1e-5));
    CHECK(x.levels == std::set<int>{L});
    CHECK(x.max_err <= tol);
  }
}

TEST_CASE("extraction stays watertight where the surface crosses a change of level (no cracks)") {
  // The root is the cube [-0.6, 0.6]^3; points cover only part of the sphere, so the rest of the
  // surface runs through coarser leaves and across the 2:1 transitions between them.
  SUBCASE("points on the upper hemisphere only, band 0") {
    const Tensor<float> P = sphere_points(100000, kR, [](const Eigen::Vector3d& d) { return d.z() > 0; });
    const Octree o = Octree::build({&P}, {.max_depth = 7, .min_points = 8, .band = 0},
                                   Eigen::Vector3d::Constant(-0.6), 1.2);
    const Extraction x = extract_sphere(o);
    check_closed_sphere(x);
    CHECK(x.levels.size() >= 4);
    MESSAGE("hemisphere: crossing leaves at " << x.levels.size() << " levels, " << *x.levels.begin() << ".."
                                                << *x.levels.rbegin());
  }
  SUBCASE("points on a small cap (15 degrees), band 1") {
    const Tensor<float> P = sphere_points(400000, kR, [](const Eigen::Vector3d& d) { return d.x() > std::cos(0.26); });
    const Octree o = Octree::build({&P}, {.max_depth = 8, .min_points = 8, .band = 1},
                                   Eigen::Vector3d::Constant(-0.6), 1.2);
    const Extraction x = extract_sphere(o);
    check_closed_sphere(x);
    CHECK(x.levels.size() >= 4);
    CHECK(x.levels.count(8) == 1);
  }
}

TEST_CASE("octree tets conform: each interior triangle is in exactly two tets, the rest on the root, volumes tile it") {
  const Tensor<float> P = sphere_points(30000, kR, [](const Eigen::Vector3d& d) { return d.z() > 0.3; });
  for (int band : {0, 2}) {
    CAPTURE(band);
    const Octree o = Octree::build({&P}, {.max_depth = 6, .min_points = 4, .band = band},
                                   Eigen::Vector3d::Constant(-0.6), 1.2);
    OctreeStats st;
    const TetMesh tm = octree_tets(o, &st);
    REQUIRE(st.nodes == tm.nodes.rows());
    REQUIRE(st.tets == tm.tets.rows());
    const auto q = lattice(o, tm);
    const int64_t top = int64_t(2) << o.max_depth();
    // Nodes are distinct lattice points and all are used.
    std::set<std::array<int64_t, 3>> distinct(q.begin(), q.end());
    CHECK(distinct.size() == q.size());
    std::vector<char> used(q.size(), 0);
    std::map<std::array<int32_t, 3>, int> faces;
    int64_t vol6 = 0, nonpositive = 0, nonpositive_float = 0;
    for (int64_t t = 0; t < tm.tets.rows(); ++t) {
      int32_t v[4];
      for (int r = 0; r < 4; ++r) used[std::size_t(v[r] = tm.tets(t, r))] = 1;
      Eigen::Matrix<int64_t, 3, 3> M;
      Eigen::Matrix3d Mf;
      for (int r = 0; r < 3; ++r)
        for (int a = 0; a < 3; ++a) {
          M(a, r) = q[std::size_t(v[r + 1])][std::size_t(a)] - q[std::size_t(v[0])][std::size_t(a)];
          Mf(a, r) = double(tm.nodes(v[r + 1], a)) - double(tm.nodes(v[0], a));
        }
      const int64_t det = M(0, 0) * (M(1, 1) * M(2, 2) - M(1, 2) * M(2, 1)) - M(0, 1) * (M(1, 0) * M(2, 2) - M(1, 2) * M(2, 0)) +
                          M(0, 2) * (M(1, 0) * M(2, 1) - M(1, 1) * M(2, 0));
      nonpositive += det <= 0;
      nonpositive_float += !(Mf.determinant() > 0);
      vol6 += det;
      for (int f = 0; f < 4; ++f) {
        std::array<int32_t, 3> k{v[(f + 1) % 4], v[(f + 2) % 4], v[(f + 3) % 4]};
        std::sort(k.begin(), k.end());
        ++faces[k];
      }
    }
    CHECK(nonpositive == 0);
    CHECK(nonpositive_float == 0);
    CHECK(vol6 == 6 * top * top * top);
    CHECK(std::count(used.begin(), used.end(), 0) == 0);
    int64_t bad = 0, boundary = 0;
    for (const auto& [k, count] : faces) {
      bool on_root = false;
      for (int a = 0; a < 3; ++a)
        for (int64_t side : {int64_t(0), top}) {
          bool all = true;
          for (int32_t v : k) all = all && q[std::size_t(v)][std::size_t(a)] == side;
          on_root = on_root || all;
        }
      boundary += on_root;
      bad += on_root ? count != 1 : count != 2;
    }
    CHECK(bad == 0);
    CHECK(boundary > 0);
    MESSAGE("band " << band << ": " << st.leaves << " leaves, " << st.nodes << " nodes, " << st.tets << " tets, "
                    << faces.size() << " faces");
  }
}

TEST_CASE("leaves tile the root and face- or edge-adjacent leaves differ by at most one level (2:1)") {
  const Tensor<float> A = sphere_points(200000, kR, [](const Eigen::Vector3d& d) { return d.z() > 0.5; });
  const Tensor<float> B = sphere_points(2000, 0.2);
  for (int band : {0, 1}) {
    CAPTURE(band);
    const Octree o = Octree::build({&A, &B}, {.max_depth = 7, .min_points = 8, .band = band});
    const std::vector<int> lev = paint(o);
    CHECK(std::count(lev.begin(), lev.end(), -1) == 0);
    CHECK(std::count(lev.begin(), lev.end(), -2) == 0);
    CHECK(max_level_jump(o) <= 1);
    CHECK(o.stats().depth == 7);
  }
}

TEST_CASE("K rule: a cell with >= K points splits, one with fewer is a leaf; depth never exceeds L") {
  SUBCASE("one point in each octant: K = 8 splits the root once, K = 9 keeps it") {
    Tensor<float> P(8, 3);
    for (int c = 0; c < 8; ++c) P.row(c) << float(c >> 2) - 0.5f, float((c >> 1) & 1) - 0.5f, float(c & 1) - 0.5f;
    const Octree o8 = Octree::build({&P}, {.max_depth = 9, .min_points = 8, .band = 1}, Eigen::Vector3d::Constant(-1), 2);
    CHECK(o8.leaves().size() == 8);
    CHECK(o8.stats().leaves_at_depth[1] == 8);
    const Octree o9 = Octree::build({&P}, {.max_depth = 9, .min_points = 9, .band = 1}, Eigen::Vector3d::Constant(-1), 2);
    CHECK(o9.leaves().size() == 1);
    OctreeStats st;
    const TetMesh tm = octree_tets(o9, &st);
    CHECK(st.nodes == 8);
    CHECK(st.tets == 6);
  }
  SUBCASE("leaves above depth L hold fewer than K points; coincident points stop at depth L") {
    std::mt19937 rng(3);
    std::normal_distribution<float> g(0.f, 0.05f);
    Tensor<float> P(20000, 3);
    for (int64_t i = 0; i < P.rows(); ++i)
      for (int a = 0; a < 3; ++a) P(i, a) = i % 4 == 0 ? 0.3f : g(rng);  // a quarter coincide at (0.3,0.3,0.3)
    for (int K : {1, 8, 64}) {
      CAPTURE(K);
      const Octree o = Octree::build({&P}, {.max_depth = 8, .min_points = K, .band = 0});
      const double inv = double(int64_t(1) << 8) / o.root_size();
      std::vector<int64_t> count(o.leaves().size(), 0);
      for (int64_t i = 0; i < P.rows(); ++i) {
        int32_t v[3];
        for (int a = 0; a < 3; ++a) v[a] = int32_t(std::floor((double(P(i, a)) - o.root_min()[a]) * inv));
        const int32_t l = o.leaf_containing(v[0], v[1], v[2]);
        const OctreeCell& c = o.leaves()[std::size_t(l)];
        const int s = 8 - c.level;
        REQUIRE(((v[0] >> s) == c.x && (v[1] >> s) == c.y && (v[2] >> s) == c.z));
        ++count[std::size_t(l)];
      }
      int64_t over = 0;
      for (std::size_t l = 0; l < count.size(); ++l) over += o.leaves()[l].level < 8 && count[l] >= K;
      CHECK(over == 0);
      CHECK(o.stats().depth == 8);
      for (const OctreeCell& c : o.leaves()) CHECK_LE(c.level, 8);
    }
  }
}

TEST_CASE("leaves equal a brute-force K rule + band + 2:1 balance reference (only forced splits)") {
  const auto [P1, P2] = blobs();
  const int L = 5;
  for (int K : {1, 4, 16})
    for (int band : {0, 1, 2}) {
      CAPTURE(K);
      CAPTURE(band);
      const Octree o = Octree::build({&P1, &P2}, {.max_depth = L, .min_points = K, .band = band});
      std::vector<VoxelPoint> vox;
      append_voxels(o, P1, L, vox);
      append_voxels(o, P2, L, vox);
      CHECK(paint(o) == reference_levels(vox, L, K, band));
    }
}

TEST_CASE("graded depths: each set refines to its own depth; leaves equal the brute-force reference") {
  const auto [P1, P2] = blobs();
  const int L = 5;
  const Octree box = Octree::build({&P1, &P2}, {.max_depth = 0});  // the automatic root of the blobs
  const Eigen::Vector3d lo = box.root_min();
  const double side = box.root_size();
  for (const auto& d : {std::array<int, 2>{5, 3}, std::array<int, 2>{2, 5}, std::array<int, 2>{4, 4}, std::array<int, 2>{0, 3}})
    for (int K : {1, 8})
      for (int band : {0, 1, 2}) {
        const int d1 = d[0], d2 = d[1];
        CAPTURE(d1);
        CAPTURE(d2);
        CAPTURE(K);
        CAPTURE(band);
        const Octree o = Octree::build_graded({{&P1, d1}, {&P2, d2}}, {.max_depth = L, .min_points = K, .band = band}, lo, side);
        std::vector<VoxelPoint> vox;
        append_voxels(o, P1, d1, vox);
        append_voxels(o, P2, d2, vox);
        CHECK(paint(o) == reference_levels(vox, L, K, band));
        CHECK(max_level_jump(o) <= 1);
        // Nothing is finer than the deepest set (balance refines only coarser leaves).
        CHECK(o.stats().depth <= std::max(d1, d2));
      }
  // Depth -1 is max_depth: the same tree as the plain build.
  const Octree a = Octree::build_graded({{&P1, -1}, {&P2, 5}}, {.max_depth = 5, .min_points = 4}, lo, side);
  const Octree b = Octree::build({&P1, &P2}, {.max_depth = 5, .min_points = 4}, lo, side);
  CHECK(paint(a) == paint(b));
  CHECK_THROWS_WITH_AS(Octree::build_graded({{&P1, 6}}, {.max_depth = 5}, lo, side), doctest::Contains("point set 0"), Error);
  CHECK_THROWS_AS(Octree::build_graded({{&P1, -2}}, {.max_depth = 5}, lo, side), Error);
}

TEST_CASE("graded extraction: a sphere refined to depth 7 on one half and 5 on the other stays watertight") {
  const Tensor<float> up = sphere_points(200000, kR, [](const Eigen::Vector3d& d) { return d.z() > 0; });
  const Tensor<float> down = sphere_points(20000, kR, [](const Eigen::Vector3d& d) { return d.z() <= 0; });
  const Octree o = Octree::build_graded({{&up, 7}, {&down, 5}}, {.max_depth = 7, .min_points = 8, .band = 1},
                                 Eigen::Vector3d::Constant(-0.6), 1.2);
  const Extraction x = extract_sphere(o);
  check_closed_sphere(x);
  CHECK(x.levels.count(7) == 1);
  CHECK(x.levels.count(5) == 1);
  CHECK(*x.levels.begin() >= 5);
}

TEST_CASE("octree_tet_counts gives the nodes and tets octree_tets builds") {
  const auto [P1, P2] = blobs();
  for (int band : {0, 2}) {
    const Octree box = Octree::build({&P1, &P2}, {.max_depth = 0});
    const Octree o = Octree::build_graded({{&P1, 6}, {&P2, 4}}, {.max_depth = 6, .min_points = 4, .band = band},
                                   box.root_min(), box.root_size());
    OctreeStats built;
    const TetMesh tm = octree_tets(o, &built);
    const OctreeStats counted = octree_tet_counts(o);
    CHECK(counted.nodes == tm.nodes.rows());
    CHECK(counted.tets == tm.tets.rows());
    CHECK(counted.leaves == built.leaves);
    CHECK(counted.leaves_at_depth == built.leaves_at_depth);
  }
}

TEST_CASE("the band makes every voxel within band rings of a K-rule full-depth point leaf a full-depth leaf") {
  // Seeds are the full-depth leaves of the K-rule tree holding points: voxels with points whose parent
  // cell holds >= K points. Voxels with points that only the band refined seed nothing (no flooding).
  const Tensor<float> P = sphere_points(200000, kR, [](const Eigen::Vector3d& d) { return d.x() > 0; });
  const int L = 7, K = 8;
  for (int band : {1, 2}) {
    CAPTURE(band);
    const Octree o = Octree::build({&P}, {.max_depth = L, .min_points = K, .band = band});
    const std::vector<int> lev = paint(o);
    const int64_t n = int64_t(1) << L;
    const double inv = double(n) / o.root_size();
    std::vector<std::array<int64_t, 3>> vox;
    std::map<std::array<int64_t, 3>, int> parent_count;
    for (int64_t i = 0; i < P.rows(); ++i) {
      std::array<int64_t, 3> v;
      for (int a = 0; a < 3; ++a) v[std::size_t(a)] = std::clamp<int64_t>(int64_t(std::floor((double(P(i, a)) - o.root_min()[a]) * inv)), 0, n - 1);
      vox.push_back(v);
      ++parent_count[{v[0] / 2, v[1] / 2, v[2] / 2}];
    }
    int64_t missing = 0, seeds = 0, finest = 0;
    for (const auto& v : vox) {
      if (parent_count[{v[0] / 2, v[1] / 2, v[2] / 2}] < K) continue;
      ++seeds;
      for (int dx = -band; dx <= band; ++dx)
        for (int dy = -band; dy <= band; ++dy)
          for (int dz = -band; dz <= band; ++dz) {
            const int64_t x = v[0] + dx, y = v[1] + dy, z = v[2] + dz;
            if (x >= 0 && y >= 0 && z >= 0 && x < n && y < n && z < n) missing += lev[std::size_t((x * n + y) * n + z)] != L;
          }
    }
    for (int l : lev) finest += l == L;
    CHECK(seeds > 10000);
    CHECK(missing == 0);
    // The band is what refines: without it, far fewer voxels are full-depth leaves.
    const std::vector<int> lev0 = paint(Octree::build({&P}, {.max_depth = L, .min_points = K, .band = 0}));
    CHECK(finest > 2 * std::count(lev0.begin(), lev0.end(), L));
  }
}

TEST_CASE("node counts of the 50k-point sphere at L = 7 and 8 against the dense grid (2^L + 1)^3") {
  const Tensor<float> P = sphere_points(50000);
  for (int L : {7, 8}) {
    OctreeStats st;
    const Octree o = Octree::build({&P}, {.max_depth = L, .min_points = 8, .band = 1});
    const TetMesh tm = octree_tets(o, &st);
    const double dense = std::pow(double((1 << L) + 1), 3);
    std::string per_level;
    for (int l = 0; l <= L; ++l) per_level += " " + std::to_string(st.leaves_at_depth[std::size_t(l)]);
    MESSAGE("L = " << L << ": " << st.nodes << " nodes (" << 100.0 * double(st.nodes) / dense << "% of dense "
                   << int64_t(dense) << "), " << st.tets << " tets, " << st.leaves << " leaves, per level" << per_level);
    CHECK(st.nodes < dense / 10);
    CHECK(st.depth <= L);  // 50k points: at L = 8 few depth-7 cells hold K = 8 points
  }
}

TEST_CASE("octree and tets are the same bytes with 1 and 2 threads") {
  const Tensor<float> P = sphere_points(100000);
  auto run = [&](int threads) {
    ThreadScope scope(threads);
    const Octree o = Octree::build({&P}, {.max_depth = 8, .min_points = 8, .band = 1});
    std::vector<int32_t> tl;
    TetMesh tm = octree_tets(o, nullptr, &tl);
    return std::pair{std::move(tm), std::move(tl)};
  };
  const auto a = run(1), b = run(2);
  CHECK(same_bytes(a.first.nodes, b.first.nodes));
  CHECK(same_bytes(a.first.tets, b.first.tets));
  CHECK(a.second == b.second);
}

TEST_CASE("bad input is an Error: options, shapes, non-finite or outside points, no points") {
  const Tensor<float> P = sphere_points(100);
  CHECK_THROWS_AS(Octree::build({&P}, {.max_depth = -1}), Error);
  CHECK_THROWS_AS(Octree::build({&P}, {.max_depth = kOctreeMaxDepth + 1}), Error);
  CHECK_THROWS_AS(Octree::build({&P}, {.min_points = 0}), Error);
  CHECK_THROWS_AS(Octree::build({&P}, {.band = -1}), Error);
  CHECK_THROWS_AS(Octree::build({&P}, {.padding = -0.1f}), Error);
  Tensor<float> two(4, 2);
  two.setZero();
  CHECK_THROWS_AS(Octree::build({&two}), Error);
  Tensor<float> nan = P;
  nan(7, 1) = std::nanf("");
  CHECK_THROWS_WITH_AS(Octree::build({&P, &nan}), doctest::Contains("point set 1, row 7"), Error);
  CHECK_THROWS_AS(Octree::build({&P}, {}, Eigen::Vector3d::Constant(-0.1), 0.2), Error);  // outside
  CHECK_THROWS_AS(Octree::build({&P}, {}, Eigen::Vector3d::Constant(-1), 0), Error);
  const Tensor<float> none(0, 3);
  CHECK_THROWS_AS(Octree::build({&none}), Error);
  CHECK(Octree::build({&none}, {}, Eigen::Vector3d::Constant(-1), 2).leaves().size() == 1);
  OctreeStats st0;
  octree_tets(Octree::build({&P}, {.max_depth = 0}), &st0);  // L = 0: the root is the one leaf
  CHECK(st0.leaves == 1);
  CHECK(st0.nodes == 8);
  CHECK(st0.tets == 6);
  // Padding: the root is the points' box grown by padding times its largest extent on each side.
  const Octree o = Octree::build({&P}, {.max_depth = 3, .padding = 0.25f});
  const Eigen::RowVector3f lo = P.colwise().minCoeff(), hi = P.colwise().maxCoeff();
  const double ext = double((hi - lo).maxCoeff());
  CHECK(o.root_size() == doctest::Approx(1.5 * ext).epsilon(1e-6));
  for (int a = 0; a < 3; ++a) {
    CHECK(o.root_min()[a] <= double(lo[a]) - 0.25 * ext + 1e-6);
    CHECK(o.root_min()[a] + o.root_size() >= double(hi[a]) + 0.25 * ext - 1e-6);
  }
  CHECK_THROWS_AS(o.leaf_containing(8, 0, 0), Error);
}

TEST_CASE("benchmark: octree nodes and build time for the sphere at L = 7, 8, 9" * doctest::skip()) {
  for (int N : {50000, 200000, 1000000, 4000000}) {
    const Tensor<float> P = sphere_points(N);
    for (int L : {7, 8, 9}) {
      const auto t0 = std::chrono::steady_clock::now();
      const Octree o = Octree::build({&P}, {.max_depth = L, .min_points = 8, .band = 1});
      const auto t1 = std::chrono::steady_clock::now();
      OctreeStats st;
      const TetMesh tm = octree_tets(o, &st);
      const auto t2 = std::chrono::steady_clock::now();
      const double dense = std::pow(double((1 << L) + 1), 3);
      MESSAGE("N = " << N << " L = " << L << ": " << st.leaves << " leaves (" << st.leaves_at_depth[std::size_t(L)]
                     << " at L), " << st.nodes << " nodes (" << 100.0 * double(st.nodes) / dense << "% of dense), "
                     << st.tets << " tets; build " << std::chrono::duration<double>(t1 - t0).count() << " s, tets "
                     << std::chrono::duration<double>(t2 - t1).count() << " s");
    }
  }
}

}  // namespace test_octree
