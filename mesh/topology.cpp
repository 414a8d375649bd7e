#include <mneu/mesh/topology.hpp>

#include <algorithm>
#include <array>
#include <cstring>
#include <numeric>
#include <string>

#include <Eigen/Geometry>
#include <tbb/parallel_sort.h>

#include <mneu/core/error.hpp>

namespace mneu {

using Faces = Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor>;

namespace {

void check_indices(const Faces& F, int64_t nv) {
  for (int64_t f = 0; f < F.rows(); ++f)
    for (int q = 0; q < 3; ++q)
      if (F(f, q) < 0 || F(f, q) >= nv)
        throw Error("topology", "face " + std::to_string(f),
                    "vertex index " + std::to_string(F(f, q)) + " outside [0, " + std::to_string(nv) + ")");
}

inline uint64_t pack(int32_t a, int32_t b) { return uint64_t(uint32_t(a)) << 32 | uint32_t(b); }

// Bits of a coordinate with -0 folded onto +0, so that equal bits <=> == (NaN aside).
inline uint32_t coord_bits(float x) {
  if (x == 0.f) x = 0.f;
  uint32_t u;
  std::memcpy(&u, &x, 4);
  return u;
}

int32_t find(std::vector<int32_t>& parent, int32_t x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

}  // namespace

std::vector<int32_t> face_components(const Faces& F, int32_t* count) {
  int32_t nv = 0;
  for (int64_t f = 0; f < F.rows(); ++f) nv = std::max(nv, F.row(f).maxCoeff() + 1);
  check_indices(F, nv);
  std::vector<int32_t> parent(static_cast<std::size_t>(nv));
  std::iota(parent.begin(), parent.end(), 0);
  for (int64_t f = 0; f < F.rows(); ++f) {
    for (int q = 1; q < 3; ++q) {
      const int32_t r0 = find(parent, F(f, 0)), r = find(parent, F(f, q));
      if (r != r0) parent[std::max(r, r0)] = std::min(r, r0);
    }
  }
  std::vector<int32_t> label_of_root(static_cast<std::size_t>(nv), -1), labels(std::size_t(F.rows()));
  int32_t next = 0;
  for (int64_t f = 0; f < F.rows(); ++f) {
    int32_t& l = label_of_root[find(parent, F(f, 0))];
    if (l < 0) l = next++;
    labels[std::size_t(f)] = l;
  }
  if (count) *count = next;
  return labels;
}

TopologyReport topology_report(const Tensor<float>& V, const Faces& F) {
  const int64_t nv = V.rows(), nf = F.rows();
  if (nv > 0 && V.cols() != 3)
    throw Error("topology", "V", "#V x " + std::to_string(V.cols()) + ", expected #V x 3");
  check_indices(F, nv);
  TopologyReport rep;

  std::vector<uint64_t> directed(std::size_t(3 * nf)), undirected(std::size_t(3 * nf));
  std::vector<char> used(static_cast<std::size_t>(nv), 0);
  for (int64_t f = 0; f < nf; ++f)
    for (int q = 0; q < 3; ++q) {
      const int32_t a = F(f, q), b = F(f, (q + 1) % 3);
      directed[std::size_t(3 * f + q)] = pack(a, b);
      undirected[std::size_t(3 * f + q)] = pack(std::min(a, b), std::max(a, b));
      used[std::size_t(a)] = 1;
    }
  tbb::parallel_sort(directed.begin(), directed.end());
  tbb::parallel_sort(undirected.begin(), undirected.end());
  rep.consistently_oriented = std::adjacent_find(directed.begin(), directed.end()) == directed.end();
  int64_t edges = 0;
  for (std::size_t q = 0; q < undirected.size();) {
    std::size_t e = q;
    while (e < undirected.size() && undirected[e] == undirected[q]) ++e;
    const std::size_t uses = e - q;
    ++edges;
    if (uses == 1) ++rep.boundary_edges;
    if (uses >= 3) ++rep.nonmanifold_edges;
    q = e;
  }
  rep.watertight = nf > 0 && rep.boundary_edges == 0 && rep.nonmanifold_edges == 0;
  rep.euler = nv - edges + nf;
  rep.unreferenced_vertices = std::count(used.begin(), used.end(), 0);

  std::vector<std::array<uint32_t, 4>> pts(static_cast<std::size_t>(nv));
  for (int64_t v = 0; v < nv; ++v)
    pts[std::size_t(v)] = {coord_bits(V(v, 0)), coord_bits(V(v, 1)), coord_bits(V(v, 2)), uint32_t(v)};
  tbb::parallel_sort(pts.begin(), pts.end());
  for (std::size_t q = 1; q < pts.size(); ++q)
    if (pts[q][0] == pts[q - 1][0] && pts[q][1] == pts[q - 1][1] && pts[q][2] == pts[q - 1][2])
      ++rep.duplicate_vertices;

  for (int64_t f = 0; f < nf; ++f) {
    const int32_t a = F(f, 0), b = F(f, 1), c = F(f, 2);
    const Eigen::Vector3d p0 = V.row(a).transpose().cast<double>(), p1 = V.row(b).transpose().cast<double>(),
                          p2 = V.row(c).transpose().cast<double>();
    if (a == b || b == c || a == c || (p1 - p0).cross(p2 - p0).squaredNorm() == 0.0) ++rep.zero_area_faces;
  }

  int32_t ncomp = 0;
  if (nf > 0) face_components(F, &ncomp);
  rep.components = ncomp;
  return rep;
}

double signed_volume(const Tensor<float>& V, const Faces& F) {
  check_indices(F, V.rows());
  double vol = 0;
  for (int64_t f = 0; f < F.rows(); ++f) {
    const Eigen::Vector3d p0 = V.row(F(f, 0)).transpose().cast<double>(),
                          p1 = V.row(F(f, 1)).transpose().cast<double>(),
                          p2 = V.row(F(f, 2)).transpose().cast<double>();
    vol += p0.dot(p1.cross(p2));
  }
  return vol / 6.0;
}

}  // namespace mneu
