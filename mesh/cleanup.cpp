#include <mneu/mesh/cleanup.hpp>

#include <cmath>
#include <string>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/mesh/topology.hpp>

namespace mneu {

void validate_crop_box(const CropBox& box, const std::string& what) {
  static const char* axis[3] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(box.lo[a]) || !std::isfinite(box.hi[a]))
      throw Error(what, std::string("axis ") + axis[a], "bounds must be finite numbers");
    if (!(box.lo[a] < box.hi[a]))
      throw Error(what, std::string("axis ") + axis[a],
                  "min " + std::to_string(box.lo[a]) + " is not below max " + std::to_string(box.hi[a]) +
                      (box.lo[a] == box.hi[a] ? " (the box is empty)" : " (the box is inverted)"));
  }
}

std::int64_t remove_unused_vertices(Mesh& m) {
  const Eigen::Index nv = m.V.rows();
  std::vector<std::int32_t> remap(std::size_t(nv), -1);
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int q = 0; q < 3; ++q) {
      const std::int32_t v = m.F(f, q);
      if (v < 0 || v >= nv) throw Error("cleanup", "face " + std::to_string(f), "vertex index out of range");
      remap[std::size_t(v)] = 0;
    }
  std::int32_t next = 0;
  for (auto& r : remap)
    if (r == 0) r = next++;
  if (next == nv) return 0;
  Tensor<float> V(next, 3), C;
  const bool colours = m.C.rows() == nv && nv > 0;
  if (colours) C.resize(next, m.C.cols());
  for (Eigen::Index v = 0; v < nv; ++v) {
    const std::int32_t r = remap[std::size_t(v)];
    if (r < 0) continue;
    V.row(r) = m.V.row(v);
    if (colours) C.row(r) = m.C.row(v);
  }
  for (auto& [name, vals] : m.scalars) {
    if (std::int64_t(vals.size()) != nv) throw Error("cleanup", "scalar " + name, "length is not #V");
    std::vector<float> out(static_cast<std::size_t>(next));
    for (Eigen::Index v = 0; v < nv; ++v)
      if (remap[std::size_t(v)] >= 0) out[std::size_t(remap[std::size_t(v)])] = vals[std::size_t(v)];
    vals = std::move(out);
  }
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int q = 0; q < 3; ++q) m.F(f, q) = remap[std::size_t(m.F(f, q))];
  m.V = std::move(V);
  if (colours) m.C = std::move(C);
  return std::int64_t(nv - next);
}

CleanupReport cleanup_mesh(Mesh& m, const CleanupOptions& opt) {
  if (opt.crop) validate_crop_box(*opt.crop);
  CleanupReport rep;
  const Eigen::Index nv = m.V.rows();
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int q = 0; q < 3; ++q)
      if (m.F(f, q) < 0 || m.F(f, q) >= nv)
        throw Error("cleanup", "face " + std::to_string(f), "vertex index out of range");
  std::int32_t count = 0;
  const std::vector<std::int32_t> label = face_components(m.F, &count);
  rep.components_before = count;
  std::vector<std::int64_t> faces(std::size_t(count), 0);
  for (std::int32_t l : label) ++faces[std::size_t(l)];
  std::vector<char> keep(std::size_t(count), 1);
  if (opt.crop) {
    std::vector<char> hit(std::size_t(count), 0);
    const Eigen::Matrix4d& T = opt.crop_transform;
    for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
      const std::size_t l = std::size_t(label[std::size_t(f)]);
      if (hit[l]) continue;
      for (int q = 0; q < 3 && !hit[l]; ++q) {
        const Eigen::Index v = m.F(f, q);
        const Eigen::Vector4d p = T * Eigen::Vector4d(m.V(v, 0), m.V(v, 1), m.V(v, 2), 1.0);
        const Eigen::Vector3d x = p.head<3>() / p.w();
        if ((x.array() >= opt.crop->lo.array()).all() && (x.array() <= opt.crop->hi.array()).all()) hit[l] = 1;
      }
    }
    for (std::int32_t c = 0; c < count; ++c)
      if (!hit[std::size_t(c)]) {
        keep[std::size_t(c)] = 0;
        ++rep.removed_by_crop;
      }
  }
  if (opt.min_faces > 0)
    for (std::int32_t c = 0; c < count; ++c)
      if (keep[std::size_t(c)] && faces[std::size_t(c)] < opt.min_faces) {
        keep[std::size_t(c)] = 0;
        ++rep.removed_by_size;
      }
  if (opt.keep_largest) {
    std::int32_t best = -1;
    for (std::int32_t c = 0; c < count; ++c)
      if (keep[std::size_t(c)] && (best < 0 || faces[std::size_t(c)] > faces[std::size_t(best)])) best = c;
    for (std::int32_t c = 0; c < count; ++c)
      if (keep[std::size_t(c)] && c != best) {
        keep[std::size_t(c)] = 0;
        ++rep.removed_by_largest;
      }
  }
  FaceMat F;
  std::int64_t kept = 0;
  for (std::int32_t l : label) kept += keep[std::size_t(l)];
  F.resize(kept, 3);
  std::int64_t row = 0;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    if (keep[std::size_t(label[std::size_t(f)])]) F.row(row++) = m.F.row(f);
  rep.faces_removed = std::int64_t(m.F.rows()) - kept;
  m.F = std::move(F);
  for (std::int32_t c = 0; c < count; ++c) rep.components_after += keep[std::size_t(c)];
  rep.vertices_removed = remove_unused_vertices(m);
  return rep;
}

}  // namespace mneu
