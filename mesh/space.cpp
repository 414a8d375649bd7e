#include "mesh/space.hpp"

#include <Eigen/LU>
#include <sstream>

#include "core/error.hpp"

namespace mneu {

void transform_mesh(Mesh& m, const Eigen::Matrix4d& T) {
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector4d p(m.V(i, 0), m.V(i, 1), m.V(i, 2), 1.0);
    const Eigen::Vector4d q = T * p;
    m.V.row(i) << float(q.x() / q.w()), float(q.y() / q.w()), float(q.z() / q.w());
  }
}

void tag_space(Mesh& m, const std::string& space, const Eigen::Matrix4d& S) {
  std::vector<std::string> keep;
  for (const auto& c : m.comments)
    if (c.rfind("mneu space ", 0) != 0 && c.rfind("mneu scale_mat ", 0) != 0) keep.push_back(c);
  keep.push_back("mneu space " + space);
  std::ostringstream ss;
  ss.precision(17);
  ss << "mneu scale_mat";
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) ss << ' ' << S(r, c);
  keep.push_back(ss.str());
  m.comments = std::move(keep);
}

std::string mesh_space(const Mesh& m, const std::string& name) {
  std::string space;
  for (const auto& c : m.comments)
    if (c.rfind("mneu space ", 0) == 0) {
      space = c.substr(11);
      if (space != "world" && space != "neus")
        throw Error(name, "comment '" + c + "'", "unknown space '" + space + "' (expected world or neus)");
    }
  return space;
}

void to_neus_space(Mesh& m, const Eigen::Matrix4d& model_scale_mat, const std::string& name) {
  if (mesh_space(m, name) != "world") return;
  Eigen::Matrix4d S = model_scale_mat;
  for (const auto& c : m.comments)
    if (c.rfind("mneu scale_mat ", 0) == 0) {
      std::istringstream ss(c.substr(15));
      for (int k = 0; k < 16; ++k)
        if (!(ss >> S(k / 4, k % 4))) throw Error(name, "comment 'mneu scale_mat'", "expected 16 numbers");
    }
  if (!(std::abs(S.determinant()) > 1e-15)) throw Error(name, "comment 'mneu scale_mat'", "the transform is singular");
  transform_mesh(m, S.inverse());
}

}  // namespace mneu
