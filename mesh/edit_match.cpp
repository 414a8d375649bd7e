#include <mneu/mesh/edit_match.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

namespace {

using V3 = Eigen::Vector3d;
constexpr std::size_t kMatchChunk = 1024;
constexpr int kLeafFaces = 4;

V3 row3(const Tensor<float>& V, Eigen::Index i) { return V3(V(i, 0), V(i, 1), V(i, 2)); }

// Closest point to p on the segment a-b as the weight t of b: a + t (b - a).
double closest_on_segment(const V3& p, const V3& a, const V3& b) {
  const V3 ab = b - a;
  const double l2 = ab.squaredNorm();
  return l2 > 0 ? std::clamp((p - a).dot(ab) / l2, 0.0, 1.0) : 0.0;
}

// Closest point to p on triangle abc as barycentric weights w (Ericson, Real-Time Collision Detection,
// 5.1.5: Voronoi regions of vertices, then edges, then the face). Vertex and edge regions return exact
// zeros, which is how the caller tells which feature it landed on. Degenerate (zero-area) triangles fall
// back to the best of their three edges.
void closest_on_triangle(const V3& p, const V3& a, const V3& b, const V3& c, double w[3]) {
  const V3 ab = b - a, ac = c - a;
  const double area2 = ab.cross(ac).squaredNorm();
  if (!(area2 > 1e-24 * ab.squaredNorm() * ac.squaredNorm())) {
    const V3 P[3] = {a, b, c};
    double best = std::numeric_limits<double>::infinity();
    for (int e = 0; e < 3; ++e) {
      const int i = e, j = (e + 1) % 3;
      const double t = closest_on_segment(p, P[i], P[j]);
      const double d = (P[i] + t * (P[j] - P[i]) - p).squaredNorm();
      if (d < best) {
        best = d;
        w[0] = w[1] = w[2] = 0;
        w[i] = 1 - t;
        w[j] += t;
      }
    }
    return;
  }
  const V3 ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) { w[0] = 1; w[1] = 0; w[2] = 0; return; }
  const V3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) { w[0] = 0; w[1] = 1; w[2] = 0; return; }
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    w[0] = 1 - v; w[1] = v; w[2] = 0;
    return;
  }
  const V3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) { w[0] = 0; w[1] = 0; w[2] = 1; return; }
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double t = d2 / (d2 - d6);
    w[0] = 1 - t; w[1] = 0; w[2] = t;
    return;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    w[0] = 0; w[1] = 1 - t; w[2] = t;
    return;
  }
  const double den = 1 / (va + vb + vc);
  w[1] = vb * den;
  w[2] = vc * den;
  w[0] = 1 - w[1] - w[2];
}

std::uint64_t edge_key(std::int32_t a, std::int32_t b) {
  if (a > b) std::swap(a, b);
  return (std::uint64_t(std::uint32_t(a)) << 32) | std::uint32_t(b);
}

// Boundary edges (used by exactly one face) and the vertices on them.
struct Boundary {
  std::vector<std::uint64_t> edges;  // sorted keys
  std::vector<std::uint8_t> vertex;  // #V
  explicit Boundary(const Mesh& m) : vertex(std::size_t(m.V.rows()), 0) {
    std::vector<std::uint64_t> all;
    all.reserve(std::size_t(3 * m.F.rows()));
    for (Eigen::Index f = 0; f < m.F.rows(); ++f)
      for (int k = 0; k < 3; ++k) all.push_back(edge_key(m.F(f, k), m.F(f, (k + 1) % 3)));
    std::sort(all.begin(), all.end());
    for (std::size_t i = 0; i < all.size();) {
      std::size_t j = i;
      while (j < all.size() && all[j] == all[i]) ++j;
      if (j - i == 1) {
        edges.push_back(all[i]);
        vertex[all[i] >> 32] = 1;
        vertex[all[i] & 0xffffffffu] = 1;
      }
      i = j;
    }
  }
  bool edge(std::int32_t a, std::int32_t b) const {
    return std::binary_search(edges.begin(), edges.end(), edge_key(a, b));
  }
};

// AABB tree over the triangles of a mesh: median split of centroids along the longest axis.
class TriangleTree {
 public:
  explicit TriangleTree(const Mesh& m) : m_(m), order_(std::size_t(m.F.rows())) {
    std::iota(order_.begin(), order_.end(), 0);
    cent_.resize(order_.size());
    for (Eigen::Index f = 0; f < m.F.rows(); ++f)
      cent_[std::size_t(f)] = (row3(m.V, m.F(f, 0)) + row3(m.V, m.F(f, 1)) + row3(m.V, m.F(f, 2))) / 3.0;
    nodes_.reserve(2 * order_.size() / kLeafFaces + 2);
    build(0, int(order_.size()));
  }

  // Closest point on the mesh to p: face, barycentric weights, squared distance.
  void query(const V3& p, std::int32_t& face, double w[3], double& d2) const {
    double best = std::numeric_limits<double>::infinity();
    face = -1;
    int stack[128];
    int sp = 0;
    stack[sp++] = 0;
    while (sp > 0) {
      const Node& nd = nodes_[std::size_t(stack[--sp])];
      if (box_d2(nd, p) >= best) continue;
      if (nd.count > 0) {
        for (int k = nd.first; k < nd.first + nd.count; ++k) {
          const int f = order_[std::size_t(k)];
          double ww[3];
          const V3 a = row3(m_.V, m_.F(f, 0)), b = row3(m_.V, m_.F(f, 1)), c = row3(m_.V, m_.F(f, 2));
          closest_on_triangle(p, a, b, c, ww);
          const double d = (ww[0] * a + ww[1] * b + ww[2] * c - p).squaredNorm();
          if (d < best) {
            best = d;
            face = f;
            w[0] = ww[0]; w[1] = ww[1]; w[2] = ww[2];
          }
        }
        continue;
      }
      const int l = nd.first, r = nd.right;  // inner node: children l, r
      const double dl = box_d2(nodes_[std::size_t(l)], p), dr = box_d2(nodes_[std::size_t(r)], p);
      // Push the farther child first so the nearer is searched first and tightens `best`.
      if (dl <= dr) {
        if (dr < best) stack[sp++] = r;
        if (dl < best) stack[sp++] = l;
      } else {
        if (dl < best) stack[sp++] = l;
        if (dr < best) stack[sp++] = r;
      }
    }
    d2 = best;
  }

 private:
  struct Node {
    float lo[3], hi[3];
    int first = 0;  // leaf: first face in order_; inner: left child
    int count = 0;  // leaf: number of faces (> 0); inner: 0
    int right = 0;  // inner: right child
  };

  static double box_d2(const Node& n, const V3& p) {
    double s = 0;
    for (int k = 0; k < 3; ++k) {
      const double e = std::max({double(n.lo[k]) - p[k], 0.0, p[k] - double(n.hi[k])});
      s += e * e;
    }
    return s;
  }

  int build(int begin, int end) {
    const int id = int(nodes_.size());
    nodes_.emplace_back();
    Node nd;
    for (int k = 0; k < 3; ++k) {
      nd.lo[k] = std::numeric_limits<float>::infinity();
      nd.hi[k] = -std::numeric_limits<float>::infinity();
    }
    V3 clo = V3::Constant(std::numeric_limits<double>::infinity()), chi = -clo;
    for (int i = begin; i < end; ++i) {
      const int f = order_[std::size_t(i)];
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) {
          nd.lo[k] = std::min(nd.lo[k], m_.V(m_.F(f, j), k));
          nd.hi[k] = std::max(nd.hi[k], m_.V(m_.F(f, j), k));
        }
      clo = clo.cwiseMin(cent_[std::size_t(f)]);
      chi = chi.cwiseMax(cent_[std::size_t(f)]);
    }
    if (end - begin <= kLeafFaces) {
      nd.first = begin;
      nd.count = end - begin;
      nodes_[std::size_t(id)] = nd;
      return id;
    }
    int axis = 0;
    (chi - clo).maxCoeff(&axis);
    const int mid = (begin + end) / 2;
    std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end, [&](int a, int b) {
      const double ca = cent_[std::size_t(a)][axis], cb = cent_[std::size_t(b)][axis];
      return ca < cb || (ca == cb && a < b);
    });
    const int l = build(begin, mid);
    const int r = build(mid, end);
    nd.first = l;
    nd.count = 0;
    nd.right = r;
    nodes_[std::size_t(id)] = nd;
    return id;
  }

  const Mesh& m_;
  std::vector<int> order_;
  std::vector<V3> cent_;
  std::vector<Node> nodes_;
};

// Union-find over vertices joined by faces: the connected pieces of a mesh.
std::vector<int> components(const Mesh& m) {
  std::vector<int> parent(std::size_t(m.V.rows()));
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int x) {
    while (parent[std::size_t(x)] != x) x = parent[std::size_t(x)] = parent[std::size_t(parent[std::size_t(x)])];
    return x;
  };
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 1; k < 3; ++k) {
      const int a = find(m.F(f, 0)), b = find(m.F(f, k));
      if (a != b) parent[std::size_t(std::max(a, b))] = std::min(a, b);
    }
  for (std::size_t i = 0; i < parent.size(); ++i) parent[i] = find(int(i));
  return parent;
}

// The labels of one side: 0 unchanged, 1 moved, 2 new (added on the target / removed on the source).
std::vector<std::uint8_t> label_side(const Mesh& own, const std::vector<SurfacePoint>& match, double tol,
                                     double move_radius) {
  const std::size_t n = match.size();
  std::vector<std::uint8_t> lab(n, 2);
  const std::vector<int> comp = components(own);
  std::vector<std::uint8_t> anchored(n, 0);  // per component root: holds an unchanged vertex
  for (std::size_t i = 0; i < n; ++i)
    if (double(match[i].d2) <= tol * tol) {
      lab[i] = 0;
      anchored[std::size_t(comp[i])] = 1;
    }
  for (std::size_t i = 0; i < n; ++i) {
    if (lab[i] == 0) continue;
    const bool within = double(match[i].d2) <= move_radius * move_radius;
    lab[i] = anchored[std::size_t(comp[i])] && !match[i].on_boundary && within ? 1 : 2;
  }
  return lab;
}

std::string fmt(double x) { return format_number(x, 4); }

}  // namespace

double mean_edge_length(const Mesh& m) {
  if (m.F.rows() == 0) return 0;
  double s = 0;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) s += (row3(m.V, m.F(f, k)) - row3(m.V, m.F(f, (k + 1) % 3))).norm();
  return s / double(3 * m.F.rows());
}

std::vector<SurfacePoint> closest_surface_points(const Mesh& m, const Tensor<float>& P) {
  validate_mesh(m, "closest_surface_points mesh");
  if (P.rows() > 0 && P.cols() != 3)
    throw Error("closest_surface_points", "", "expected #P x 3 points, got " + std::to_string(P.rows()) + " x " +
                                                  std::to_string(P.cols()));
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    if (!P.row(i).allFinite()) throw Error("closest_surface_points", "point " + std::to_string(i), "non-finite coordinate");
  const TriangleTree tree(m);
  const Boundary bnd(m);
  std::vector<SurfacePoint> out(std::size_t(P.rows()));
  parallel_chunks(out.size(), kMatchChunk, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t i = b; i < e; ++i) {
      double w[3] = {0, 0, 0}, d2 = 0;
      std::int32_t f = -1;
      tree.query(row3(P, Eigen::Index(i)), f, w, d2);
      SurfacePoint& s = out[i];
      s.face = f;
      s.d2 = float(d2);
      for (int k = 0; k < 3; ++k) s.bary[k] = float(w[k]);
      // The feature it landed on: a vertex (two zero weights), an edge (one) or the face interior.
      const int zeros = (w[0] == 0) + (w[1] == 0) + (w[2] == 0);
      if (zeros == 2) {
        const int k = w[0] != 0 ? 0 : (w[1] != 0 ? 1 : 2);
        s.on_boundary = bnd.vertex[std::size_t(m.F(f, k))] != 0;
      } else if (zeros == 1) {
        const int z = w[0] == 0 ? 0 : (w[1] == 0 ? 1 : 2);
        s.on_boundary = bnd.edge(m.F(f, (z + 1) % 3), m.F(f, (z + 2) % 3));
      }
    }
  });
  return out;
}

EditDiff classify_edit(const Mesh& source, const Mesh& target, const EditMatchOptions& opt) {
  validate_mesh(source, "source mesh");
  validate_mesh(target, "target mesh");
  EditDiff d;
  d.mean_edge = mean_edge_length(source);
  d.tol = opt.tol >= 0 ? opt.tol : opt.tol_edges * d.mean_edge;
  d.move_radius = std::max(d.tol, opt.move_radius >= 0 ? opt.move_radius : opt.move_edges * d.mean_edge);
  d.color_tol = opt.color_tol;

  d.target_match = closest_surface_points(source, target.V);
  d.source_match = closest_surface_points(target, source.V);
  const auto tl = label_side(target, d.target_match, d.tol, d.move_radius);
  const auto sl = label_side(source, d.source_match, d.tol, d.move_radius);

  const std::size_t nt = tl.size(), ns = sl.size();
  d.target.resize(nt);
  d.source.resize(ns);
  d.painted.assign(nt, 0);
  d.colors_compared = source.has_colors() && target.has_colors();
  for (std::size_t i = 0; i < nt; ++i) {
    d.target[i] = TargetLabel(tl[i]);
    (tl[i] == 0 ? d.unchanged : tl[i] == 1 ? d.moved : d.added) += 1;
    if (d.colors_compared && tl[i] != 2) {
      const SurfacePoint& s = d.target_match[i];
      double diff = 0;
      for (int c = 0; c < 3; ++c) {
        double src = 0;
        for (int k = 0; k < 3; ++k) src += double(s.bary[k]) * source.C(source.F(s.face, k), c);
        diff = std::max(diff, std::abs(double(target.C(Eigen::Index(i), c)) - src));
      }
      if (diff > d.color_tol) {
        d.painted[i] = 1;
        ++d.n_painted;
      }
    }
    if (tl[i] != 0 || d.painted[i]) d.region.extend(target.V.row(Eigen::Index(i)).transpose());
  }
  for (std::size_t i = 0; i < ns; ++i) {
    d.source[i] = SourceLabel(sl[i]);
    (sl[i] == 0 ? d.source_unchanged : sl[i] == 1 ? d.source_moved : d.removed) += 1;
    if (sl[i] != 0) d.region.extend(source.V.row(Eigen::Index(i)).transpose());
  }
  return d;
}

std::string EditDiff::summary() const {
  std::string s = "target: " + std::to_string(target.size()) + " vertices: " + std::to_string(unchanged) +
                  " unchanged, " + std::to_string(moved) + " moved, " + std::to_string(added) + " added; source: " +
                  std::to_string(source.size()) + " vertices: " + std::to_string(source_unchanged) + " unchanged, " +
                  std::to_string(source_moved) + " moved, " + std::to_string(removed) + " removed; colours: ";
  s += colors_compared ? std::to_string(n_painted) + " painted" : std::string("not compared (a mesh has none)");
  if (empty()) {
    s += "; no edit detected";
  } else {
    const auto& lo = region.min();
    const auto& hi = region.max();
    s += "; edited region bbox [" + fmt(lo.x()) + " " + fmt(lo.y()) + " " + fmt(lo.z()) + "] - [" + fmt(hi.x()) +
         " " + fmt(hi.y()) + " " + fmt(hi.z()) + "]";
  }
  s += "; thresholds: tol " + fmt(tol) + ", move radius " + fmt(move_radius) + " (mean source edge " + fmt(mean_edge) +
       "), colour " + fmt(color_tol);
  return s;
}

}  // namespace mneu
