#include <mneu/mesh/mesh.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>

#include <mneu/core/error.hpp>
#include <mneu/mesh/obj.hpp>
#include <mneu/mesh/ply.hpp>

namespace mneu {

namespace {

// The checks shared by validate_mesh and the writers; degenerate faces are the caller's choice.
void check(const Mesh& m, const std::string& name, bool require_faces, bool reject_degenerate) {
  const Eigen::Index nv = m.V.rows();
  if (nv == 0) throw Error(name, "mesh", "no vertices");
  if (m.V.cols() != 3) throw Error(name, "mesh", "V has " + std::to_string(m.V.cols()) + " columns, expected 3");
  if (require_faces && m.F.rows() == 0) throw Error(name, "mesh", "no faces");
  for (Eigen::Index i = 0; i < nv; ++i)
    for (int k = 0; k < 3; ++k)
      if (!std::isfinite(m.V(i, k)))
        throw Error(name, "vertex " + std::to_string(i),
                    std::string("coordinate ") + "xyz"[k] + " is " + (std::isnan(m.V(i, k)) ? "NaN" : "infinite"));
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    for (int k = 0; k < 3; ++k) {
      const std::int32_t v = m.F(j, k);
      if (v < 0 || v >= nv)
        throw Error(name, "face " + std::to_string(j),
                    "vertex index " + std::to_string(v) + " outside [0, " + std::to_string(nv) + ")");
    }
    if (reject_degenerate && (m.F(j, 0) == m.F(j, 1) || m.F(j, 1) == m.F(j, 2) || m.F(j, 0) == m.F(j, 2)))
      throw Error(name, "face " + std::to_string(j),
                  "degenerate: repeats a vertex (" + std::to_string(m.F(j, 0)) + " " + std::to_string(m.F(j, 1)) +
                      " " + std::to_string(m.F(j, 2)) + ")");
  }
  if (m.C.rows() != 0 && (m.C.rows() != nv || m.C.cols() != 4))
    throw Error(name, "colours",
                std::to_string(m.C.rows()) + " x " + std::to_string(m.C.cols()) + ", expected " + std::to_string(nv) +
                    " x 4 or empty");
  for (const auto& [sname, values] : m.scalars)
    if (static_cast<Eigen::Index>(values.size()) != nv)
      throw Error(name, "scalar " + sname,
                  std::to_string(values.size()) + " values for " + std::to_string(nv) + " vertices");
}

// Unnormalised face normal (v1 - v0) x (v2 - v0) in double: its length is twice the triangle's area.
std::array<double, 3> cross_of(const Mesh& m, Eigen::Index j) {
  double a[3], b[3];
  for (int k = 0; k < 3; ++k) {
    const double o = m.V(m.F(j, 0), k);
    a[k] = double(m.V(m.F(j, 1), k)) - o;
    b[k] = double(m.V(m.F(j, 2), k)) - o;
  }
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}

double norm_of(const std::array<double, 3>& n) { return std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]); }

std::string lower_extension(const std::string& path) {
  const auto slash = path.find_last_of('/');
  const auto dot = path.find_last_of('.');
  if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
  std::string ext = path.substr(dot);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return ext;
}

}  // namespace

void validate_mesh(const Mesh& m, const std::string& name, bool require_faces) {
  if (!require_faces && m.V.rows() == 0 && m.F.rows() == 0) return;  // an empty point set is allowed
  check(m, name, require_faces, /*reject_degenerate=*/true);
}

void detail::check_mesh_writable(const Mesh& m, const std::string& name) {
  if (m.V.rows() == 0 && m.F.rows() == 0 && m.C.rows() == 0) {
    for (const auto& s : m.scalars)
      if (!s.second.empty()) throw Error(name, "scalar " + s.first, "values for a mesh without vertices");
    // writing an empty mesh is legal and reads back empty
  } else {
    check(m, name, /*require_faces=*/false, /*reject_degenerate=*/false);
  }
  for (std::size_t i = 0; i < m.comments.size(); ++i)
    if (m.comments[i].find_first_of("\r\n") != std::string::npos)
      throw Error(name, "comment " + std::to_string(i), "contains a line break");
}

Tensor<float> face_normals(const Mesh& m) {
  Tensor<float> N(m.F.rows(), 3);
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    const auto n = cross_of(m, j);
    const double len = norm_of(n);
    for (int k = 0; k < 3; ++k) N(j, k) = len > 0 ? float(n[k] / len) : 0.0f;
  }
  return N;
}

Tensor<float> vertex_normals(const Mesh& m) {
  // Summing the unnormalised cross products weights each face by (twice) its area.
  std::vector<std::array<double, 3>> acc(std::size_t(m.V.rows()), {0.0, 0.0, 0.0});
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    const auto n = cross_of(m, j);
    for (int c = 0; c < 3; ++c)
      for (int k = 0; k < 3; ++k) acc[std::size_t(m.F(j, c))][k] += n[k];
  }
  Tensor<float> N(m.V.rows(), 3);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const auto& n = acc[std::size_t(i)];
    const double len = norm_of(n);
    for (int k = 0; k < 3; ++k) N(i, k) = len > 0 ? float(n[k] / len) : 0.0f;
  }
  return N;
}

double mesh_area(const Mesh& m) {
  double a = 0;
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) a += 0.5 * norm_of(cross_of(m, j));
  return a;
}

double mean_edge_length(const Mesh& m) {
  if (m.F.rows() == 0) return 0;
  double s = 0;
  for (Eigen::Index f = 0; f < m.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      s += (m.V.row(m.F(f, k)).cast<double>() - m.V.row(m.F(f, (k + 1) % 3)).cast<double>()).norm();
  return s / double(3 * m.F.rows());
}

Mesh read_mesh(const std::string& path) {
  const std::string ext = lower_extension(path);
  if (ext == ".ply") return read_ply(path);
  if (ext == ".obj") return read_obj(path);
  throw Error(path, "", "unknown mesh extension '" + ext + "', expected .ply or .obj");
}

void write_mesh(const std::string& path, const Mesh& m) {
  const std::string ext = lower_extension(path);
  if (ext == ".ply") return write_ply(path, m);
  if (ext == ".obj") return write_obj(path, m);
  throw Error(path, "", "unknown mesh extension '" + ext + "', expected .ply or .obj");
}

}  // namespace mneu
