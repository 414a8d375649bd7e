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

std::string fmt(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", x);
  return b;
}

}  // namespace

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
