#include <mneu/extract/space.hpp>

#include <Eigen/LU>
#include <sstream>

#include <mneu/core/error.hpp>

namespace mneu {

namespace {
bool starts_with(const std::string& s, const char* p) { return s.rfind(p, 0) == 0; }

// The value of comment "mneu <key> <value>", trimmed of blanks at the end; `c` starts with the prefix.
std::string comment_value(const std::string& c, std::size_t prefix_len) {
  std::string v = c.substr(prefix_len);
  while (!v.empty() && (v.back() == ' ' || v.back() == '\t' || v.back() == '\r')) v.pop_back();
  return v;
}
}  // namespace

UpAxis parse_up_axis(const std::string& s, const std::string& what) {
  if (s == "z") return UpAxis::Z;
  if (s == "y") return UpAxis::Y;
  if (s.empty() || s == "file") return UpAxis::FromFile;
  throw Error(what, "", "unknown up axis '" + s + "' (expected z or y)");
}

MeshSpaceSel parse_space_sel(const std::string& s, const std::string& what) {
  if (s == "world") return MeshSpaceSel::World;
  if (s == "neus") return MeshSpaceSel::Neus;
  if (s.empty() || s == "file") return MeshSpaceSel::FromFile;
  throw Error(what, "", "unknown space '" + s + "' (expected file, world or neus)");
}

void inherit_frame(Mesh& edited, const Mesh& reference) {
  auto has = [](const Mesh& m, const char* prefix) {
    for (const auto& c : m.comments)
      if (c.rfind(prefix, 0) == 0) return true;
    return false;
  };
  const bool space = has(edited, "mneu space "), up = has(edited, "mneu up ");
  for (const auto& c : reference.comments) {
    const bool is_space = c.rfind("mneu space ", 0) == 0 || c.rfind("mneu scale_mat ", 0) == 0;
    const bool is_up = c.rfind("mneu up ", 0) == 0;
    if ((is_space && !space) || (is_up && !up)) edited.comments.push_back(c);
  }
}

Eigen::Matrix4d up_rotation(UpAxis up) {
  Eigen::Matrix4d R = Eigen::Matrix4d::Identity();
  if (up == UpAxis::Y) {
    // x' = x, y' = z, z' = -y: -90 degrees about x.
    R.topLeftCorner<3, 3>() << 1, 0, 0,  //
        0, 0, 1,                         //
        0, -1, 0;
  } else if (up != UpAxis::Z) {
    throw Error("up_rotation", "", "needs z or y, not 'from file'");
  }
  return R;
}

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
    if (!starts_with(c, "mneu space ") && !starts_with(c, "mneu scale_mat ")) keep.push_back(c);
  keep.push_back("mneu space " + space);
  std::ostringstream ss;
  ss.precision(17);
  ss << "mneu scale_mat";
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) ss << ' ' << S(r, c);
  keep.push_back(ss.str());
  m.comments = std::move(keep);
}

void tag_up(Mesh& m, UpAxis up) {
  if (up != UpAxis::Z && up != UpAxis::Y) throw Error("tag_up", "", "needs z or y, not 'from file'");
  std::vector<std::string> keep;
  for (const auto& c : m.comments)
    if (!starts_with(c, "mneu up ")) keep.push_back(c);
  keep.push_back(up == UpAxis::Y ? "mneu up y" : "mneu up z");
  m.comments = std::move(keep);
}

std::string mesh_space(const Mesh& m, const std::string& name) {
  std::string space;
  for (const auto& c : m.comments)
    if (starts_with(c, "mneu space ")) {
      space = comment_value(c, 11);
      if (space != "world" && space != "neus")
        throw Error(name, "comment '" + c + "'", "unknown space '" + space + "' (expected world or neus)");
    }
  return space;
}

UpAxis mesh_up(const Mesh& m, const std::string& name) {
  UpAxis up = UpAxis::Z;
  for (const auto& c : m.comments)
    if (starts_with(c, "mneu up ")) {
      const std::string v = comment_value(c, 8);
      if (v == "z") up = UpAxis::Z;
      else if (v == "y") up = UpAxis::Y;
      else throw Error(name, "comment '" + c + "'", "unknown up axis '" + v + "' (expected z or y)");
    }
  return up;
}

void to_neus_space(Mesh& m, const Eigen::Matrix4d& model_scale_mat, const std::string& name, UpAxis up,
                   MeshSpaceSel space) {
  // Read (and so check) both comments first, whatever the overrides: a malformed tag is an error.
  const std::string tagged = mesh_space(m, name);
  const UpAxis file_up = mesh_up(m, name);
  const UpAxis use_up = up == UpAxis::FromFile ? file_up : up;
  if (use_up == UpAxis::Y) transform_mesh(m, up_rotation(UpAxis::Y).transpose());
  const bool world = space == MeshSpaceSel::FromFile ? tagged == "world" : space == MeshSpaceSel::World;
  if (!world) return;
  Eigen::Matrix4d S = model_scale_mat;
  if (space == MeshSpaceSel::FromFile)
    for (const auto& c : m.comments)
      if (starts_with(c, "mneu scale_mat ")) {
        std::istringstream ss(c.substr(15));
        for (int k = 0; k < 16; ++k)
          if (!(ss >> S(k / 4, k % 4)))
            throw Error(name, "comment 'mneu scale_mat'", "expected 16 numbers");
      }
  if (!S.allFinite() || !(std::abs(S.determinant()) > 1e-15))
    throw Error(name, "comment 'mneu scale_mat'", "the transform is singular or not finite");
  transform_mesh(m, S.inverse());
}

Mesh read_user_mesh(const std::string& path, const Eigen::Matrix4d& model_scale_mat, UpAxis up, MeshSpaceSel space,
                    bool require_faces) {
  Mesh m = read_mesh(path);
  to_neus_space(m, model_scale_mat, path, up, space);
  validate_mesh(m, path, require_faces);
  return m;
}

Mesh read_user_mesh(const std::string& path, const NeusModel& model, UpAxis up, MeshSpaceSel space,
                    bool require_faces) {
  return read_user_mesh(path, model.config().scale_mat, up, space, require_faces);
}

Eigen::Matrix4d file_frame(const std::string& space, const Eigen::Matrix4d& scale_mat, UpAxis up) {
  if (space != "world" && space != "neus")
    throw Error("file_frame", "space", "unknown space '" + space + "' (expected world or neus)");
  const Eigen::Matrix4d T = space == "world" ? scale_mat : Eigen::Matrix4d::Identity();
  return up_rotation(up) * T;
}

void to_file_frame(Mesh& m, const std::string& space, const Eigen::Matrix4d& scale_mat, UpAxis up) {
  transform_mesh(m, file_frame(space, scale_mat, up));
  tag_space(m, space, scale_mat);
  tag_up(m, up);
}

}  // namespace mneu
