#include <mneu/mesh/closest_point.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>

#include <Eigen/Geometry>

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

// A zero-area triangle: the best of its three edges (an end of an edge is that vertex).
TrianglePoint closest_on_edges(const V3& p, const V3 (&P)[3]) {
  TrianglePoint best;
  double best_d = std::numeric_limits<double>::infinity();
  for (int e = 0; e < 3; ++e) {
    const int i = e, j = (e + 1) % 3;
    const double t = closest_on_segment(p, P[i], P[j]);
    const double d = (P[i] + t * (P[j] - P[i]) - p).squaredNorm();
    if (d < best_d) {
      best_d = d;
      best.w[0] = best.w[1] = best.w[2] = 0;
      best.w[i] = 1 - t;
      best.w[j] += t;
      best.feature = t == 0 ? TrianglePoint::Feature(TrianglePoint::VertexA + i)
                     : t == 1 ? TrianglePoint::Feature(TrianglePoint::VertexA + j)
                              : TrianglePoint::Feature(TrianglePoint::EdgeAB + e);
    }
  }
  return best;
}

TrianglePoint on(TrianglePoint::Feature f, double w0, double w1, double w2) {
  TrianglePoint t;
  t.w[0] = w0;
  t.w[1] = w1;
  t.w[2] = w2;
  t.feature = f;
  return t;
}

}  // namespace

TrianglePoint closest_point_on_triangle(const V3& p, const V3& a, const V3& b, const V3& c) {
  const V3 ab = b - a, ac = c - a;
  const double area2 = ab.cross(ac).squaredNorm();
  if (!(area2 > 1e-24 * ab.squaredNorm() * ac.squaredNorm())) return closest_on_edges(p, {a, b, c});
  const V3 ap = p - a;
  const double d1 = ab.dot(ap), d2 = ac.dot(ap);
  if (d1 <= 0 && d2 <= 0) return on(TrianglePoint::VertexA, 1, 0, 0);
  const V3 bp = p - b;
  const double d3 = ab.dot(bp), d4 = ac.dot(bp);
  if (d3 >= 0 && d4 <= d3) return on(TrianglePoint::VertexB, 0, 1, 0);
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double v = d1 / (d1 - d3);
    return on(TrianglePoint::EdgeAB, 1 - v, v, 0);
  }
  const V3 cp = p - c;
  const double d5 = ab.dot(cp), d6 = ac.dot(cp);
  if (d6 >= 0 && d5 <= d6) return on(TrianglePoint::VertexC, 0, 0, 1);
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double t = d2 / (d2 - d6);
    return on(TrianglePoint::EdgeCA, 1 - t, 0, t);
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    return on(TrianglePoint::EdgeBC, 0, 1 - t, t);
  }
  const double den = 1 / (va + vb + vc);
  const double w1 = vb * den, w2 = vc * den;
  return on(TrianglePoint::Interior, 1 - w1 - w2, w1, w2);
}

namespace {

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

  // Closest point on the mesh to p: face, the point on it, squared distance.
  void query(const V3& p, std::int32_t& face, TrianglePoint& tp, double& d2) const {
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
          const V3 a = row3(m_.V, m_.F(f, 0)), b = row3(m_.V, m_.F(f, 1)), c = row3(m_.V, m_.F(f, 2));
          const TrianglePoint t = closest_point_on_triangle(p, a, b, c);
          const double d = (t.point(a, b, c) - p).squaredNorm();
          if (d < best) {
            best = d;
            face = f;
            tp = t;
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

}  // namespace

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
      TrianglePoint tp;
      double d2 = 0;
      std::int32_t f = -1;
      tree.query(row3(P, Eigen::Index(i)), f, tp, d2);
      SurfacePoint& s = out[i];
      s.face = f;
      s.d2 = float(d2);
      for (int k = 0; k < 3; ++k) s.bary[k] = float(tp.w[k]);
      // The feature it landed on: a vertex or an edge of the face (on the boundary or not), or its interior.
      if (tp.feature >= TrianglePoint::VertexA) {
        s.on_boundary = bnd.vertex[std::size_t(m.F(f, tp.feature - TrianglePoint::VertexA))] != 0;
      } else if (tp.feature >= TrianglePoint::EdgeAB) {
        const int e = tp.feature - TrianglePoint::EdgeAB;  // edge (e, e + 1 mod 3)
        s.on_boundary = bnd.edge(m.F(f, e), m.F(f, (e + 1) % 3));
      }
    }
  });
  return out;
}


}  // namespace mneu
