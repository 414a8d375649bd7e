#include <mneu/optim/scripted_edits.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <sstream>

#include <mneu/core/error.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/topology.hpp>

namespace mneu::optim {

using Eigen::Index;
using Eigen::Vector3d;

const char* to_string(ScriptedEditKind k) {
  switch (k) {
    case ScriptedEditKind::Add: return "add";
    case ScriptedEditKind::Remove: return "remove";
    case ScriptedEditKind::Deform: return "deform";
    case ScriptedEditKind::Paint: return "paint";
  }
  return "?";
}

ScriptedEditKind scripted_edit_kind(const std::string& name) {
  for (ScriptedEditKind k : kAllScriptedEdits)
    if (name == to_string(k)) return k;
  throw Error("scripted edit", name, "unknown edit (expected add, remove, deform or paint)");
}

Mesh icosphere(const Vector3d& c, double r, int level) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                             {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<int, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11},
                                       {1, 5, 9},  {5, 11, 4}, {11, 10, 2}, {10, 7, 6}, {7, 1, 8},
                                       {3, 9, 4},  {3, 4, 2},  {3, 2, 6},   {3, 6, 8},  {3, 8, 9},
                                       {4, 9, 5},  {2, 4, 11}, {6, 2, 10},  {8, 6, 7},  {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int l = 0; l < level; ++l) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      const std::pair<int, int> key(std::min(a, b), std::max(a, b));
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[std::size_t(a)] + v[std::size_t(b)]).normalized());
      return mid[key] = int(v.size()) - 1;
    };
    std::vector<std::array<int, 3>> g;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), cc = midpoint(tri[2], tri[0]);
      g.push_back({tri[0], a, cc});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], cc, b});
      g.push_back({a, b, cc});
    }
    f = std::move(g);
  }
  Mesh m;
  m.V.resize(Index(v.size()), 3);
  for (std::size_t i = 0; i < v.size(); ++i) m.V.row(Index(i)) = (c + r * v[i]).transpose().cast<float>();
  m.F.resize(Index(f.size()), 3);
  for (std::size_t i = 0; i < f.size(); ++i) m.F.row(Index(i)) << f[i][0], f[i][1], f[i][2];
  return m;
}

namespace {

Vector3d vtx(const Mesh& m, Index i) { return m.V.row(i).transpose().cast<double>(); }

// The faces of m with keep[f], their vertices renumbered in order of first use in the old numbering.
// map: old vertex -> new (-1 if dropped).
Mesh keep_faces(const Mesh& m, const std::vector<std::uint8_t>& keep, std::vector<Index>& map) {
  std::vector<std::uint8_t> used(std::size_t(m.V.rows()), 0);
  Index nf = 0;
  for (Index f = 0; f < m.F.rows(); ++f)
    if (keep[std::size_t(f)]) {
      ++nf;
      for (int k = 0; k < 3; ++k) used[std::size_t(m.F(f, k))] = 1;
    }
  map.assign(std::size_t(m.V.rows()), -1);
  Index nv = 0;
  for (Index i = 0; i < m.V.rows(); ++i)
    if (used[std::size_t(i)]) map[std::size_t(i)] = nv++;
  Mesh out;
  out.V.resize(nv, 3);
  if (m.has_colors()) out.C.resize(nv, 4);
  for (Index i = 0; i < m.V.rows(); ++i)
    if (map[std::size_t(i)] >= 0) {
      out.V.row(map[std::size_t(i)]) = m.V.row(i);
      if (m.has_colors()) out.C.row(map[std::size_t(i)]) = m.C.row(i);
    }
  out.F.resize(nf, 3);
  Index j = 0;
  for (Index f = 0; f < m.F.rows(); ++f)
    if (keep[std::size_t(f)]) {
      for (int k = 0; k < 3; ++k) out.F(j, k) = std::int32_t(map[std::size_t(m.F(f, k))]);
      ++j;
    }
  out.comments = m.comments;
  return out;
}

// Appends mesh b (no colours needed) to a; b's vertices get colour rgb when a has colours.
void append(Mesh& a, const Mesh& b, const Eigen::Vector3f& rgb) {
  const Index n0 = a.V.rows(), f0 = a.F.rows();
  const bool col = a.has_colors();
  Tensorf V(n0 + b.V.rows(), 3);
  V << a.V, b.V;
  FaceMat F(f0 + b.F.rows(), 3);
  F.topRows(f0) = a.F;
  F.bottomRows(b.F.rows()) = b.F.array() + std::int32_t(n0);
  if (col) {
    Tensorf C(V.rows(), 4);
    C.topRows(n0) = a.C;
    for (Index i = 0; i < b.V.rows(); ++i) C.row(n0 + i) << rgb.x(), rgb.y(), rgb.z(), 1.f;
    a.C = std::move(C);
  }
  a.V = std::move(V);
  a.F = std::move(F);
}

// Of the faces with sel[f], those of the largest set connected through shared vertices
// (mesh/topology.hpp face_components; the first in component order among equals).
std::vector<std::uint8_t> largest_component(const Mesh& m, const std::vector<std::uint8_t>& sel) {
  std::vector<Index> faces;
  for (Index f = 0; f < m.F.rows(); ++f)
    if (sel[std::size_t(f)]) faces.push_back(f);
  std::vector<std::uint8_t> out(sel.size(), 0);
  if (faces.empty()) return out;
  FaceMat F(Index(faces.size()), 3);
  for (std::size_t i = 0; i < faces.size(); ++i) F.row(Index(i)) = m.F.row(faces[i]);
  std::int32_t count = 0;
  const std::vector<std::int32_t> label = face_components(F, &count);
  std::vector<Index> size(std::size_t(count), 0);
  for (std::int32_t l : label) ++size[std::size_t(l)];
  const auto best = std::max_element(size.begin(), size.end()) - size.begin();
  for (std::size_t i = 0; i < faces.size(); ++i) out[std::size_t(faces[i])] = label[i] == best;
  return out;
}

// Boundary loops of m: each a cycle of directed boundary edges (a -> b as the faces use them).
std::vector<std::vector<Index>> boundary_loops(const Mesh& m) {
  std::map<std::pair<Index, Index>, int> directed;
  for (Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) directed[{m.F(f, k), m.F(f, (k + 1) % 3)}] += 1;
  std::multimap<Index, Index> next;
  for (const auto& [e, n] : directed)
    if (!directed.count({e.second, e.first})) next.emplace(e.first, e.second);
  std::vector<std::vector<Index>> loops;
  while (!next.empty()) {
    auto it = next.begin();
    const Index start = it->first;
    std::vector<Index> loop{start};
    Index cur = it->second;
    next.erase(it);
    for (std::size_t guard = 0; cur != start && guard < directed.size(); ++guard) {
      loop.push_back(cur);
      auto jt = next.find(cur);
      if (jt == next.end()) break;  // an open chain (non-manifold rim): stop here
      cur = jt->second;
      next.erase(jt);
    }
    if (cur == start && loop.size() >= 3) loops.push_back(std::move(loop));
  }
  return loops;
}

void finish(ScriptedEdit& e, const Mesh& source) {
  std::vector<Eigen::Vector3f> pts;
  for (std::size_t i = 0; i < e.changed.size(); ++i)
    if (e.changed[i]) pts.push_back(e.target.V.row(Index(i)).transpose());
  for (std::size_t i = 0; i < e.removed.size(); ++i)
    if (e.removed[i]) pts.push_back(source.V.row(Index(i)).transpose());
  e.region.resize(Index(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) e.region.row(Index(i)) = pts[i].transpose();
  if (e.painted.empty()) e.painted.assign(std::size_t(e.target.V.rows()), 0);
  validate_mesh(e.target, std::string("scripted ") + to_string(e.kind) + " target");
}

ScriptedEdit edit_add(const Mesh& source, const ScriptedEditOptions& o) {
  ScriptedEdit e;
  const Vector3d c = o.body_centre + (o.body_radius + o.add_radius - o.add_sink) * o.add_direction.normalized();
  const double r = o.add_radius;
  // Drop the source faces with a vertex inside the new sphere.
  std::vector<std::uint8_t> keep(std::size_t(source.F.rows()), 1);
  e.removed.assign(std::size_t(source.V.rows()), 0);
  for (Index f = 0; f < source.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if ((vtx(source, source.F(f, k)) - c).norm() < r) keep[std::size_t(f)] = 0;
  std::vector<Index> map;
  e.target = keep_faces(source, keep, map);
  for (std::size_t i = 0; i < map.size(); ++i)
    if (map[i] < 0) e.removed[i] = 1;
  // The sphere, at about the source's resolution, without the faces inside the source surface.
  const double h = mean_edge_length(source);
  const int level = std::clamp(int(std::lround(std::log2(1.05 * r / std::max(h, 1e-6)))), 1, 5);
  const Mesh ball = icosphere(c, r, level);
  const std::vector<SurfacePoint> sp = closest_surface_points(source, ball.V);
  const Tensorf fn = face_normals(source);
  std::vector<std::uint8_t> inside(std::size_t(ball.V.rows()), 0);
  for (Index i = 0; i < ball.V.rows(); ++i) {
    const SurfacePoint& s = sp[std::size_t(i)];
    Vector3d q = Vector3d::Zero();
    for (int k = 0; k < 3; ++k) q += double(s.bary[k]) * vtx(source, source.F(s.face, k));
    inside[std::size_t(i)] = (vtx(ball, i) - q).dot(fn.row(s.face).transpose().cast<double>()) < 0;
  }
  std::vector<std::uint8_t> bkeep(std::size_t(ball.F.rows()), 1);
  for (Index f = 0; f < ball.F.rows(); ++f)
    if (inside[std::size_t(ball.F(f, 0))] && inside[std::size_t(ball.F(f, 1))] && inside[std::size_t(ball.F(f, 2))])
      bkeep[std::size_t(f)] = 0;
  std::vector<Index> bmap;
  const Mesh piece = keep_faces(ball, bkeep, bmap);
  const Index n0 = e.target.V.rows();
  append(e.target, piece, o.add_rgb);
  e.changed.assign(std::size_t(e.target.V.rows()), 0);
  for (Index i = n0; i < e.target.V.rows(); ++i) e.changed[std::size_t(i)] = 1;
  std::ostringstream s;
  s << "add: a sphere of radius " << r << " at (" << c.transpose() << "), " << piece.V.rows() << " vertices added, "
    << std::count(e.removed.begin(), e.removed.end(), 1) << " source vertices inside it removed";
  e.description = s.str();
  return e;
}

ScriptedEdit edit_remove(const Mesh& source, const ScriptedEditOptions& o) {
  ScriptedEdit e;
  auto knob_d = [&](const Vector3d& p) { return (p - o.knob_centre).norm() - o.knob_radius; };
  auto body_d = [&](const Vector3d& p) { return (p - o.body_centre).norm() - o.body_radius; };
  std::vector<std::uint8_t> on(std::size_t(source.F.rows()), 0);
  for (Index f = 0; f < source.F.rows(); ++f) {
    const Vector3d c = (vtx(source, source.F(f, 0)) + vtx(source, source.F(f, 1)) + vtx(source, source.F(f, 2))) / 3;
    on[std::size_t(f)] = knob_d(c) < o.remove_reach && body_d(c) > o.remove_above_body;
  }
  const std::vector<std::uint8_t> drop = largest_component(source, on);
  std::vector<std::uint8_t> keep(std::size_t(source.F.rows()), 1);
  std::vector<std::uint8_t> touched(std::size_t(source.V.rows()), 0);
  Index dropped = 0;
  for (Index f = 0; f < source.F.rows(); ++f)
    if (drop[std::size_t(f)]) {
      keep[std::size_t(f)] = 0;
      ++dropped;
      for (int k = 0; k < 3; ++k) touched[std::size_t(source.F(f, k))] = 1;
    }
  if (dropped == 0) throw Error("scripted remove", "", "no face of the source mesh lies on the knob");
  std::vector<Index> map;
  e.target = keep_faces(source, keep, map);
  e.removed.assign(std::size_t(source.V.rows()), 0);
  for (std::size_t i = 0; i < map.size(); ++i)
    if (map[i] < 0) e.removed[i] = 1;
  // Close the holes this made: loops made only of vertices the removed faces touched.
  std::vector<std::uint8_t> rim(std::size_t(e.target.V.rows()), 0);
  for (std::size_t i = 0; i < map.size(); ++i)
    if (map[i] >= 0 && touched[i]) rim[std::size_t(map[i])] = 1;
  const auto loops = boundary_loops(e.target);
  std::vector<Eigen::Vector3f> newv;
  std::vector<Eigen::Vector4f> newc;
  std::vector<std::array<std::int32_t, 3>> newf;
  const bool col = e.target.has_colors();
  for (const auto& loop : loops) {
    if (!std::all_of(loop.begin(), loop.end(), [&](Index i) { return rim[std::size_t(i)] != 0; })) continue;
    Vector3d c = Vector3d::Zero();
    Eigen::Vector4f cc = Eigen::Vector4f::Zero();
    for (Index i : loop) {
      c += vtx(e.target, i);
      if (col) cc += e.target.C.row(i).transpose();
    }
    c /= double(loop.size());
    cc /= float(loop.size());
    c = o.body_centre + o.body_radius * (c - o.body_centre).normalized();  // onto the body sphere
    const std::int32_t ci = std::int32_t(e.target.V.rows() + Index(newv.size()));
    newv.push_back(c.cast<float>());
    newc.push_back(cc);
    for (std::size_t k = 0; k < loop.size(); ++k) {
      const Index a = loop[k], b = loop[(k + 1) % loop.size()];
      newf.push_back({std::int32_t(b), std::int32_t(a), ci});  // the boundary edge a -> b used the other way
    }
  }
  const Index n0 = e.target.V.rows(), f0 = e.target.F.rows();
  e.target.V.conservativeResize(n0 + Index(newv.size()), 3);
  if (col) e.target.C.conservativeResize(n0 + Index(newv.size()), 4);
  for (std::size_t i = 0; i < newv.size(); ++i) {
    e.target.V.row(n0 + Index(i)) = newv[i].transpose();
    if (col) e.target.C.row(n0 + Index(i)) = newc[i].transpose();
  }
  e.target.F.conservativeResize(f0 + Index(newf.size()), 3);
  for (std::size_t i = 0; i < newf.size(); ++i) e.target.F.row(f0 + Index(i)) << newf[i][0], newf[i][1], newf[i][2];
  e.changed.assign(std::size_t(e.target.V.rows()), 0);
  for (Index i = n0; i < e.target.V.rows(); ++i) e.changed[std::size_t(i)] = 1;
  std::ostringstream s;
  s << "remove: the knob, " << std::count(e.removed.begin(), e.removed.end(), 1) << " source vertices removed, "
    << newv.size() << " hole(s) closed by fans";
  e.description = s.str();
  return e;
}

ScriptedEdit edit_deform(const Mesh& source, const ScriptedEditOptions& o) {
  ScriptedEdit e;
  e.target = source;
  e.changed.assign(std::size_t(source.V.rows()), 0);
  e.removed.assign(std::size_t(source.V.rows()), 0);
  const Vector3d top = o.body_centre + Vector3d(0, 0, o.body_radius);
  Index moved = 0;
  for (Index i = 0; i < source.V.rows(); ++i) {
    const double rho = (vtx(source, i) - top).norm() / o.deform_radius;
    if (rho >= 1) continue;
    const double w = (1 - rho * rho) * (1 - rho * rho);
    e.target.V(i, 2) += float(o.deform_height * w);
    if (o.deform_height * w > 1e-5) e.changed[std::size_t(i)] = e.removed[std::size_t(i)] = 1, ++moved;
  }
  if (moved == 0) throw Error("scripted deform", "", "no vertex of the source mesh lies near the top of the body");
  std::ostringstream s;
  s << "deform: the top of the body pulled up by " << o.deform_height << " (falloff radius " << o.deform_radius << "), "
    << moved << " vertices moved";
  e.description = s.str();
  return e;
}

ScriptedEdit edit_paint(const Mesh& source, const ScriptedEditOptions& o) {
  if (!source.has_colors()) throw Error("scripted paint", "", "the source mesh has no colours (extract it with --colors)");
  ScriptedEdit e;
  e.geometry = false;
  e.target = source;
  e.changed.assign(std::size_t(source.V.rows()), 0);
  e.painted.assign(std::size_t(source.V.rows()), 0);
  e.removed.assign(std::size_t(source.V.rows()), 0);
  Index n = 0;
  for (Index i = 0; i < source.V.rows(); ++i) {
    const Vector3d p = vtx(source, i);
    const double db = std::abs((p - o.body_centre).norm() - o.body_radius);
    const double dk = std::abs((p - o.knob_centre).norm() - o.knob_radius);
    // The body: closer to its sphere than to the knob, and not on the handle or base (which stick out).
    const bool body = db < dk && db < 0.03 && std::abs(p.z() - o.paint_z) <= o.paint_half_width;
    if (!body) continue;
    e.target.C.row(i) << o.paint_rgb.x(), o.paint_rgb.y(), o.paint_rgb.z(), 1.f;
    e.changed[std::size_t(i)] = e.painted[std::size_t(i)] = 1;
    ++n;
  }
  if (n == 0) throw Error("scripted paint", "", "no body vertex of the source mesh lies in the stripe");
  std::ostringstream s;
  s << "paint: a stripe |z - " << o.paint_z << "| <= " << o.paint_half_width << " on the body, " << n << " vertices painted ("
    << o.paint_rgb.transpose() << ")";
  e.description = s.str();
  return e;
}

}  // namespace

ScriptedEdit make_scripted_edit(const Mesh& source, ScriptedEditKind kind, const ScriptedEditOptions& opt) {
  validate_mesh(source, "source mesh");
  ScriptedEdit e;
  switch (kind) {
    case ScriptedEditKind::Add: e = edit_add(source, opt); break;
    case ScriptedEditKind::Remove: e = edit_remove(source, opt); break;
    case ScriptedEditKind::Deform: e = edit_deform(source, opt); break;
    case ScriptedEditKind::Paint: e = edit_paint(source, opt); break;
  }
  e.kind = kind;
  finish(e, source);
  return e;
}

}  // namespace mneu::optim
