#include <mneu/mesh/grid.hpp>

#include <cmath>
#include <limits>
#include <string>

#include <mneu/core/error.hpp>

namespace mneu {

Eigen::Vector3f RegularGrid::node(int64_t idx) const {
  const int64_t nn = int64_t(n) * n;
  const int64_t ijk[3] = {idx / nn, (idx / n) % n, idx % n};
  const float last = float(n - 1);
  Eigen::Vector3f p;
  for (int a = 0; a < 3; ++a) p[a] = bmin[a] + (bmax[a] - bmin[a]) * (float(ijk[a]) / last);
  return p;
}

void validate_grid(const RegularGrid& g) {
  if (g.n < 2 || g.n > (1 << 20))
    throw Error("grid", "n", "nodes per axis is " + std::to_string(g.n) + ", expected 2 .. 1048576");
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(g.bmin[a]) || !std::isfinite(g.bmax[a]) || !(g.bmin[a] < g.bmax[a]))
      throw Error("grid", "axis " + std::to_string(a),
                  "box [" + std::to_string(g.bmin[a]) + ", " + std::to_string(g.bmax[a]) +
                      "] is not a finite interval with bmin < bmax");
  }
}

RegularGrid make_grid(int n, const Eigen::Vector3f& bmin, const Eigen::Vector3f& bmax) {
  RegularGrid g;
  g.n = n;
  g.bmin = bmin;
  g.bmax = bmax;
  validate_grid(g);
  return g;
}

void grid_positions(const RegularGrid& g, int64_t begin, int64_t end, float* xyz_out) {
  if (begin < 0 || begin > end || end > g.num_nodes())
    throw Error("grid", "grid_positions",
                "node range [" + std::to_string(begin) + ", " + std::to_string(end) + ") is outside [0, " +
                    std::to_string(g.num_nodes()) + ")");
  for (int64_t idx = begin; idx < end; ++idx) {
    const Eigen::Vector3f p = g.node(idx);
    float* o = xyz_out + 3 * (idx - begin);
    o[0] = p[0];
    o[1] = p[1];
    o[2] = p[2];
  }
}

TetMesh to_tet_mesh(const RegularGrid& g) {
  validate_grid(g);
  if (g.num_nodes() > std::numeric_limits<int32_t>::max())
    throw Error("grid", "to_tet_mesh",
                "n = " + std::to_string(g.n) + " gives more nodes than int32 tet indices can address");
  const int n = g.n;
  TetMesh tm;
  tm.nodes.resize(g.num_nodes(), 3);
  grid_positions(g, 0, g.num_nodes(), tm.nodes.data());
  const int64_t m = n - 1;
  tm.tets.resize(6 * m * m * m, 4);
  int64_t row = 0;
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j)
      for (int k = 0; k < m; ++k) {
        const int64_t base = (int64_t(i) * n + j) * n + k;
        for (const auto& t : kKuhnTets) {
          for (int q = 0; q < 4; ++q) tm.tets(row, q) = int32_t(base + g.corner_offset(t[q]));
          ++row;
        }
      }
  return tm;
}

}  // namespace mneu
