// tools/cli/view_data.cpp: see view_data.hpp.
#include "view_data.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <sstream>

#include <Eigen/LU>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/mesh/edit_match.hpp>

namespace mneu::cli::view {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string file_name(const std::string& path) { return fs::path(path).filename().string(); }

// The scale_mat a mesh records ("mneu space world" with "mneu scale_mat ..."), if any.
std::optional<Eigen::Matrix4d> recorded_scale_mat(const Mesh& m, const std::string& name) {
  if (mesh_space(m, name) != "world") return std::nullopt;
  for (const auto& c : m.comments)
    if (c.rfind("mneu scale_mat ", 0) == 0) {
      Eigen::Matrix4d S;
      std::istringstream ss(c.substr(15));
      for (int k = 0; k < 16; ++k)
        if (!(ss >> S(k / 4, k % 4))) throw Error(name, "comment 'mneu scale_mat'", "expected 16 numbers");
      return S;
    }
  return std::nullopt;
}

// The affine map file -> NeuS space that to_neus_space applies to a mesh with these comments, found by
// applying it to four points (the origin and the unit axes).
Eigen::Matrix4d file_to_neus(const Mesh& m, const Eigen::Matrix4d& model_S, const std::string& name) {
  Mesh probe;
  probe.V = Tensorf::Zero(4, 3);
  for (int k = 0; k < 3; ++k) probe.V(k + 1, k) = 1.f;
  probe.comments = m.comments;
  to_neus_space(probe, model_S, name);
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  const Eigen::Vector3d o = probe.V.row(0).cast<double>().transpose();
  for (int k = 0; k < 3; ++k) T.block<3, 1>(0, k) = probe.V.row(k + 1).cast<double>().transpose() - o;
  T.block<3, 1>(0, 3) = o;
  return T;
}

Mesh read_existing(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(path, "", "no such file");
  return read_mesh(path);
}

// A mesh as read, brought into NeuS space: its own comments say its frame; `reference` (the first mesh
// as read) lends its frame to a mesh saved without them.
Mesh to_neus(Mesh m, const std::string& path, const Mesh* reference, const Eigen::Matrix4d& model_S) {
  if (reference) inherit_frame(m, *reference);
  to_neus_space(m, model_S, path);
  validate_mesh(m, path);
  return m;
}

void label_edit(DisplayMesh& edited, const Mesh& source_neus, const Mesh& edited_neus) {
  const EditDiff d = classify_edit(source_neus, edited_neus);
  edited.labels.resize(d.target.size());
  for (std::size_t i = 0; i < d.target.size(); ++i) {
    VertexLabel l = d.target[i] == TargetLabel::Unchanged ? VertexLabel::Unchanged
                    : d.target[i] == TargetLabel::Moved   ? VertexLabel::Moved
                                                          : VertexLabel::Added;
    if (l != VertexLabel::Added && d.painted[i]) l = VertexLabel::Painted;
    edited.labels[i] = std::uint8_t(l);
  }
  edited.source_labels.resize(d.source.size());
  for (std::size_t i = 0; i < d.source.size(); ++i)
    edited.source_labels[i] = std::uint8_t(d.source[i] == SourceLabel::Unchanged ? SourceVertexLabel::Unchanged
                                           : d.source[i] == SourceLabel::Moved   ? SourceVertexLabel::Moved
                                                                                 : SourceVertexLabel::Removed);
  edited.diff = {{"summary", d.summary()},
                 {"unchanged", d.unchanged},
                 {"moved", d.moved},
                 {"added", d.added},
                 {"painted", d.n_painted},
                 {"source_unchanged", d.source_unchanged},
                 {"source_moved", d.source_moved},
                 {"removed", d.removed},
                 {"colors_compared", d.colors_compared}};
}

const std::vector<float>* scalar(const Mesh& m, const char* name) {
  for (const auto& [n, v] : m.scalars)
    if (n == name) return &v;
  return nullptr;
}

// The ramp scale `mneu grad` recorded ("mneu grad ramp viridis scale S"); the largest magnitude without it.
double grad_ramp_scale(const Mesh& m, const std::vector<float>& mag) {
  for (const auto& c : m.comments)
    if (c.rfind("mneu grad ramp viridis scale ", 0) == 0) {
      const double s = std::atof(c.c_str() + 29);
      if (s > 0 && std::isfinite(s)) return s;
    }
  float mx = 0;
  for (float v : mag)
    if (std::isfinite(v)) mx = std::max(mx, v);
  return mx > 0 ? mx : 1.0;
}

DisplayMesh read_grad_mesh(const std::string& path, const Mesh* reference, const Eigen::Matrix4d& model_S,
                           const Eigen::Matrix4d& S) {
  Mesh m = read_existing(path);
  if (reference) inherit_frame(m, *reference);
  const Eigen::Matrix4d to_display = S * file_to_neus(m, model_S, path);
  m = to_neus(std::move(m), path, nullptr, model_S);
  const std::vector<float>* mag = scalar(m, "grad_mag");
  if (!mag) throw Error(path, "", "has no grad_mag vertex property: expected the PLY that `mneu grad` writes");
  DisplayMesh g;
  g.name = file_name(path);
  g.path = path;
  g.grad_mag = *mag;
  g.ramp_scale = grad_ramp_scale(m, *mag);
  const std::vector<float>*gx = scalar(m, "gx"), *gy = scalar(m, "gy"), *gz = scalar(m, "gz");
  g.grad_mode = gx && gy && gz ? "geometry" : scalar(m, "gr") ? "color" : "unknown";
  if (g.grad_mode == "geometry") {
    // dL/dV is a covector: dL/dx_display = A^-T dL/dx_file for x_display = A x_file + t.
    const Eigen::Matrix3d AinvT = to_display.topLeftCorner<3, 3>().inverse().transpose();
    g.grad.resize(m.V.rows(), 3);
    for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
      const std::size_t k = std::size_t(i);
      const Eigen::Vector3d v = AinvT * Eigen::Vector3d((*gx)[k], (*gy)[k], (*gz)[k]);
      for (int c = 0; c < 3; ++c) g.grad(i, c) = float(v[c]);
    }
  }
  transform_mesh(m, S);
  g.mesh = std::move(m);
  return g;
}

}  // namespace

json read_grad_report(const std::string& path) {
  std::istringstream ss(read_file(path));
  json j;
  try {
    ss >> j;  // the first JSON value; what follows it ("wrote grad.ply") is left unread
  } catch (const json::exception& e) {
    throw Error(path, "", std::string("expected the JSON that `mneu grad --json` prints: ") + e.what());
  }
  if (!j.is_object() || !j.contains("params") || !j["params"].is_array())
    throw Error(path, "", "expected the JSON that `mneu grad --json` prints (an object with a \"params\" table)");
  for (std::size_t k = 0; k < j["params"].size(); ++k) {
    const json& r = j["params"][k];
    const bool ok = r.is_object() && r.value("name", json()).is_string() && r.value("shape", json()).is_array() &&
                    r["shape"].size() == 2 && r["shape"][0].is_number_integer() && r["shape"][1].is_number_integer() &&
                    r.value("norm", json()).is_number() && r.value("grad_norm", json()).is_number() &&
                    r.value("grad_max_abs", json()).is_number() && r.value("finite", json()).is_boolean();
    if (!ok)
      throw Error(path, "params[" + std::to_string(k) + "]",
                  "expected {name, shape [rows, cols], norm, grad_norm, grad_max_abs, finite}");
  }
  return j;
}

ViewData load_view_data(const ViewInputs& in) {
  ViewData d;
  const Eigen::Matrix4d model_S = in.model_scale_mat.value_or(Eigen::Matrix4d::Identity());
  std::vector<Mesh> raw;
  for (const auto& path : in.meshes) raw.push_back(read_existing(path));
  if (in.model_scale_mat)
    d.S = *in.model_scale_mat;
  else if (!raw.empty())
    d.S = recorded_scale_mat(raw.front(), in.meshes.front()).value_or(Eigen::Matrix4d::Identity());
  else if (!in.grad.empty())
    d.S = recorded_scale_mat(read_existing(in.grad), in.grad).value_or(Eigen::Matrix4d::Identity());
  if (!d.S.allFinite() || !(std::abs(d.S.determinant()) > 1e-15))
    throw Error("scale_mat", "", "the NeuS -> world transform is singular or not finite");
  Mesh first;  // the first mesh's comments: the frame of edited meshes saved without them
  if (!raw.empty()) first.comments = raw.front().comments;
  std::vector<Mesh> neus;
  for (std::size_t k = 0; k < raw.size(); ++k) {
    Mesh m = to_neus(std::move(raw[k]), in.meshes[k], k ? &first : nullptr, model_S);
    DisplayMesh dm;
    dm.name = file_name(in.meshes[k]);
    dm.path = in.meshes[k];
    dm.mesh = m;
    transform_mesh(dm.mesh, d.S);
    if (k > 0) label_edit(dm, neus.front(), m);
    neus.push_back(std::move(m));
    d.meshes.push_back(std::move(dm));
  }
  if (!in.grad.empty()) {
    d.grad = read_grad_mesh(in.grad, raw.empty() ? nullptr : &first, model_S, d.S);
    std::string report = in.grad_json;
    std::error_code ec;
    const fs::path beside = fs::path(in.grad).replace_extension(".json");
    if (report.empty() && fs::exists(beside, ec)) report = beside.string();
    if (!report.empty()) {
      d.grad_report = read_grad_report(report);
      d.grad_report_path = report;
    }
  }
  return d;
}

namespace {

// Builds the payload: the header lists the arrays, their bytes follow it, each padded to 4.
class PayloadWriter {
 public:
  template <class T>
  void add(const std::string& name, const char* type, const T* data, std::size_t count) {
    arrays_.push_back({{"name", name}, {"type", type}, {"count", count}, {"offset", blob_.size()}});
    blob_.append(reinterpret_cast<const char*>(data), count * sizeof(T));
    blob_.append((4 - blob_.size() % 4) % 4, '\0');
  }
  std::string finish(json header) {
    header["arrays"] = arrays_;
    std::string h = header.dump();
    h.append((4 - h.size() % 4) % 4, ' ');
    const std::uint32_t n = std::uint32_t(h.size());
    std::string out = "MNV1";
    for (int k = 0; k < 4; ++k) out.push_back(char((n >> (8 * k)) & 0xFF));  // little-endian
    return out + h + blob_;
  }

 private:
  json arrays_ = json::array();
  std::string blob_;
};

}  // namespace

std::string encode_mesh(const DisplayMesh& dm) {
  const Mesh& m = dm.mesh;
  PayloadWriter w;
  const std::size_t nv = std::size_t(m.V.rows()), nf = std::size_t(m.F.rows());
  w.add("position", "f32", m.V.data(), nv * 3);  // row-major: x y z per vertex
  if (m.has_colors()) {
    std::vector<std::uint8_t> c(nv * 3);
    for (std::size_t i = 0; i < nv; ++i)
      for (int k = 0; k < 3; ++k)
        c[i * 3 + k] = std::uint8_t(std::lround(std::clamp(m.C(Eigen::Index(i), k), 0.f, 1.f) * 255.f));
    w.add("color", "u8", c.data(), c.size());
  }
  std::vector<std::uint32_t> idx(nf * 3);
  for (std::size_t f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) idx[f * 3 + k] = std::uint32_t(m.F(Eigen::Index(f), k));
  w.add("index", "u32", idx.data(), idx.size());
  if (!dm.labels.empty()) w.add("label", "u8", dm.labels.data(), dm.labels.size());
  if (!dm.source_labels.empty()) w.add("source_label", "u8", dm.source_labels.data(), dm.source_labels.size());
  if (!dm.grad_mag.empty()) w.add("grad_mag", "f32", dm.grad_mag.data(), dm.grad_mag.size());
  if (dm.grad.rows() > 0) w.add("grad", "f32", dm.grad.data(), std::size_t(dm.grad.size()));
  return w.finish({{"name", dm.name}, {"vertices", nv}, {"faces", nf}});
}

json describe(const ViewData& d) {
  json meshes = json::array();
  for (const auto& m : d.meshes)
    meshes.push_back({{"name", m.name},
                      {"vertices", m.mesh.V.rows()},
                      {"faces", m.mesh.F.rows()},
                      {"colors", m.mesh.has_colors()},
                      {"diff", m.diff}});
  json S = json::array();
  for (int r = 0; r < 4; ++r) S.push_back({d.S(r, 0), d.S(r, 1), d.S(r, 2), d.S(r, 3)});
  json grad = nullptr;
  if (d.grad)
    grad = {{"name", d.grad->name},
            {"vertices", d.grad->mesh.V.rows()},
            {"faces", d.grad->mesh.F.rows()},
            {"mode", d.grad->grad_mode},
            {"ramp_scale", d.grad->ramp_scale},
            {"vectors", d.grad->grad.rows() > 0},
            {"report", d.grad_report},
            {"report_file", d.grad_report_path.empty() ? "" : file_name(d.grad_report_path)}};
  return {{"frame", {{"space", "world"}, {"up", "z"}, {"scale_mat", S}}}, {"meshes", meshes}, {"grad", grad}};
}

std::string base64(const std::string& bytes) {
  static const char* tbl = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((bytes.size() + 2) / 3 * 4);
  std::size_t i = 0;
  for (; i + 2 < bytes.size(); i += 3) {
    const std::uint32_t v = std::uint32_t(std::uint8_t(bytes[i])) << 16 | std::uint32_t(std::uint8_t(bytes[i + 1])) << 8 |
                            std::uint8_t(bytes[i + 2]);
    for (int k = 3; k >= 0; --k) out.push_back(tbl[(v >> (6 * k)) & 63]);
  }
  if (i < bytes.size()) {
    std::uint32_t v = std::uint32_t(std::uint8_t(bytes[i])) << 16;
    if (i + 1 < bytes.size()) v |= std::uint32_t(std::uint8_t(bytes[i + 1])) << 8;
    out.push_back(tbl[(v >> 18) & 63]);
    out.push_back(tbl[(v >> 12) & 63]);
    out.push_back(i + 1 < bytes.size() ? tbl[(v >> 6) & 63] : '=');
    out.push_back('=');
  }
  return out;
}

}  // namespace mneu::cli::view
