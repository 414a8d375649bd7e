#pragma once
// extract/coarse_cells.hpp: the coarse grid of the banded evaluation and of the high-resolution export,
// and their rule for an active coarse cell (one routine, so that both see the same cells).
#include <algorithm>
#include <cmath>
#include <vector>

#include <Eigen/Core>

namespace mneu {

// Coarse node coordinates along one axis of n fine nodes: 0, stride, 2 stride, ..., and n - 1.
inline std::vector<int> coarse_axis(int n, int stride) {
  std::vector<int> cc;
  for (int i = 0; i < n - 1; i += stride) cc.push_back(i);
  cc.push_back(n - 1);
  return cc;
}

// Whether coarse cell (a, b, c) is active: its corners' values (corner(q), q = 4 dx + 2 dy + dz, the
// level already subtracted) differ in sign or some |value| is below band * the cell's diagonal.
// cell: one fine cell's extent.
template <class Corner>
bool coarse_cell_active(const std::vector<int>& cc, int a, int b, int c, const Eigen::Vector3f& cell, float band,
                        Corner&& corner) {
  const float diag = (cell.cwiseProduct(Eigen::Vector3f(float(cc[a + 1] - cc[a]), float(cc[b + 1] - cc[b]),
                                                        float(cc[c + 1] - cc[c]))))
                         .norm();
  float mn = 1e30f;
  int npos = 0, nneg = 0;
  for (int q = 0; q < 8; ++q) {
    const float v = corner(q);
    mn = std::min(mn, std::abs(v));
    (v > 0 ? npos : nneg)++;
  }
  return (npos && nneg) || mn < band * diag;
}

}  // namespace mneu
