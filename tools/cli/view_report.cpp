// tools/cli/view_report.cpp: see view_report.hpp.
#include "view_report.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>

#include <Eigen/Geometry>
#include <Eigen/LU>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include "io_util.hpp"
#include "render_util.hpp"
#include "view_data.hpp"
#include "view_page.hpp"

namespace mneu::cli::view {

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// A NeuS-space camera in the display frame (x_display = S x_neus): centre S c, axes A R (A = S's linear
// part) made orthonormal again, the same horizontal field of view.
json display_camera(const Camera& c, const Eigen::Matrix4d& S) {
  const Eigen::Matrix3d A = S.topLeftCorner<3, 3>();
  const Eigen::Vector3d eye = (S * c.c2w.col(3)).head<3>();
  const Eigen::Vector3d z = (A * c.c2w.block<3, 1>(0, 2)).normalized();
  Eigen::Vector3d y = A * c.c2w.block<3, 1>(0, 1);
  y = (y - y.dot(z) * z).normalized();
  const Eigen::Vector3d x = y.cross(z);
  json m = json::array();
  for (int r = 0; r < 4; ++r)
    for (int k = 0; k < 4; ++k) m.push_back(r == 3 ? double(k == 3) : k == 0 ? x[r] : k == 1 ? y[r] : k == 2 ? z[r] : eye[r]);
  return {{"c2w", m}, {"fov_x", 2 * std::atan(0.5 * c.width / c.fx)}, {"width", c.width}, {"height", c.height}};
}

json embed_images(const std::vector<ReportImage>& images, const Eigen::Matrix4d& S, std::size_t& budget, json& omitted) {
  json out = json::array();
  for (const auto& im : images) {
    std::error_code ec;
    if (!fs::exists(im.path, ec)) continue;  // a render the run did not make
    const std::string bytes = read_file(im.path);
    const Image8 img = decode_png(bytes, im.path);
    json j{{"caption", im.caption}, {"group", im.group}, {"name", fs::path(im.path).filename().string()},
           {"width", img.width}, {"height", img.height}};
    if (im.camera) j["camera"] = display_camera(*im.camera, S);
    if (bytes.size() * 4 / 3 > budget) {
      omitted.push_back({{"name", j["name"]}, {"bytes", bytes.size()}});
      continue;
    }
    budget -= bytes.size() * 4 / 3;
    j["data"] = base64(bytes);
    out.push_back(j);
  }
  return out;
}

std::string write_report_of(const ReportInput& in, const ViewData& d) {
  json data = describe(d);
  data["mode"] = "report";
  data["title"] = in.title;
  data["metrics"] = in.metrics;
  json omitted = json::array();
  std::size_t budget = kMaxEmbeddedBytes;
  data["images"] = embed_images(in.images, d.S, budget, omitted);
  json payloads = json::array();
  for (const auto& m : d.meshes) {
    const std::string p = encode_mesh(m);
    if (p.size() * 4 / 3 > budget) {
      omitted.push_back({{"name", m.name}, {"bytes", p.size()}});
      payloads.push_back(nullptr);
      continue;
    }
    budget -= p.size() * 4 / 3;
    payloads.push_back(base64(p));
  }
  data["payloads"] = payloads;
  data["omitted"] = omitted;
  const std::string path = (fs::path(in.dir) / "index.html").string();
  write_file_atomic(path, static_page(read_three(in.three_dir.empty() ? kDefaultThreeDir : in.three_dir), data.dump()));
  return path;
}

json read_metrics(const std::string& path) {
  std::error_code ec;
  if (path.empty() || !fs::exists(path, ec)) return nullptr;
  json j = json::parse(read_file(path), nullptr, false);
  return j.is_discarded() ? json(nullptr) : j;
}

// The centroid (NeuS space) of what the edit changed: moved, added and painted vertices of the edited
// mesh and moved and removed ones of the source; the whole source when nothing changed.
Eigen::Vector3d edit_centre(const ViewData& d) {
  const Eigen::Matrix4d Si = d.S.inverse();
  Eigen::Vector3d sum = Eigen::Vector3d::Zero(), all = Eigen::Vector3d::Zero();
  double n = 0;
  const DisplayMesh &src = d.meshes[0], &dst = d.meshes[1];
  for (Eigen::Index i = 0; i < src.mesh.V.rows(); ++i) {
    const Eigen::Vector3d p = src.mesh.V.row(i).cast<double>().transpose();
    all += p;
    if (src.mesh.V.rows() == Eigen::Index(dst.source_labels.size()) && dst.source_labels[std::size_t(i)] != 0) sum += p, n += 1;
  }
  for (Eigen::Index i = 0; i < dst.mesh.V.rows(); ++i)
    if (dst.labels[std::size_t(i)] != 0) sum += dst.mesh.V.row(i).cast<double>().transpose(), n += 1;
  const Eigen::Vector3d c = n > 0 ? Eigen::Vector3d(sum / n) : Eigen::Vector3d(all / std::max<double>(1, double(src.mesh.V.rows())));
  return (Si * c.homogeneous()).head<3>();
}

// Looks at c from 2.5 NeuS units away, from the side c lies on and a little from above.
Camera view_of_point(const Eigen::Vector3d& c, int size) {
  Eigen::Vector3d dir = c.norm() > 1e-6 ? c.normalized() : Eigen::Vector3d(1, 0, 0);
  dir = (dir + Eigen::Vector3d(0, 0, 0.35)).normalized();
  return look_at(2.5 * dir, c, Eigen::Vector3d::UnitZ(), size, size, 0.9);
}

void render_to(const std::string& path, const NeusModel& m, const Camera& cam) {
  const Tensorf rays = camera_rays(cam);
  write_png(path, to_png(render_rays(m, rays, RenderOptions{}).rgb, cam.width, cam.height));
}

}  // namespace

std::string write_report(const ReportInput& in) {
  ViewInputs vi;
  vi.meshes = in.meshes;
  vi.model_scale_mat = in.scale_mat;
  return write_report_of(in, load_view_data(vi));
}

void write_demo_report(const std::string& dir, const Globals& g) {
  try {
    ReportInput in;
    in.dir = dir;
    in.title = "mneu demo";
    in.metrics = read_metrics((fs::path(dir) / "metrics.json").string());
    auto path = [&](const std::string& f) { return (fs::path(dir) / f).string(); };
    in.meshes.push_back(path("source.ply"));
    std::vector<std::string> edits;
    if (in.metrics.is_object() && in.metrics.value("edits", json()).is_array())
      for (const auto& e : in.metrics["edits"])
        if (e.value("name", json()).is_string()) edits.push_back(e["name"].get<std::string>());  // "edit" is its summary
    for (const auto& e : edits) {
      in.meshes.push_back(path("edit_" + e + ".ply"));
      in.images.push_back({e + ": before", e, path("render_" + e + "_before.png"), std::nullopt});
      in.images.push_back({e + ": after", e, path("render_" + e + "_after.png"), std::nullopt});
    }
    in.images.push_back({"summary: rows = edits; columns = source mesh, edited mesh, before, after", "summary",
                         path("summary.png"), std::nullopt});
    const std::string out = write_report(in);
    if (!g.quiet) std::printf("report: %s (open it in a browser; works from file://)\n", out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mneu: warning: the report %s/index.html was not written: %s\n", dir.c_str(), e.what());
  }
}

void write_edit_report(const Globals& g, const std::string& model, const std::string& source, const std::string& target,
                       const std::string& edited_model, const std::string& metrics) {
  if (g.run_dir.empty()) return;
  try {
    const NeusModel before = load_model_arg(model, std::nullopt), after = load_model_arg(edited_model, std::nullopt);
    ReportInput in;
    in.dir = g.run_dir;
    in.title = "mneu edit";
    in.meshes = {source, target};
    in.scale_mat = before.config().scale_mat;
    in.metrics = read_metrics(metrics);
    ViewInputs vi;
    vi.meshes = in.meshes;
    vi.model_scale_mat = in.scale_mat;
    const ViewData d = load_view_data(vi);
    const Camera cam = view_of_point(edit_centre(d), 128);
    const std::string b = (fs::path(g.run_dir) / "render_before.png").string(), a = (fs::path(g.run_dir) / "render_after.png").string();
    render_to(b, before, cam);
    render_to(a, after, cam);
    in.images = {{"before: " + fs::path(model).filename().string(), "edit", b, cam},
                 {"after: " + fs::path(edited_model).filename().string(), "edit", a, cam}};
    const std::string out = write_report_of(in, d);
    if (!g.quiet) std::printf("report: %s (open it in a browser; works from file://)\n", out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mneu: warning: the report in %s was not written: %s\n", g.run_dir.c_str(), e.what());
  }
}

}  // namespace mneu::cli::view
