// extract/raster.cpp: see raster.hpp. Triangles are projected with Camera::project, binned per fixed row
// chunk, and each chunk keeps its own z-buffer rows, so the image does not depend on the thread count.
#include <mneu/extract/raster.hpp>

#include <algorithm>
#include <cmath>
#include <limits>

#include <Eigen/Geometry>  // cross() (added by "motion": test_mesh did not link without it)

#include <mneu/core/parallel.hpp>

namespace mneu {

namespace {
struct Projected {
  Eigen::Vector2d p[3];
  double z[3];
  bool ok = false;
};
}  // namespace

Image8 rasterize_mesh(const Mesh& mesh, const Camera& cam, const RasterOptions& opt,
                      std::vector<std::uint8_t>* coverage) {
  validate_mesh(mesh, "mesh", false);
  const int W = cam.width, H = cam.height;
  Image8 img;
  img.width = W;
  img.height = H;
  img.channels = 3;
  img.data.assign(std::size_t(W) * H * 3, 0);
  std::vector<float> rgb(std::size_t(W) * H * 3);
  for (std::size_t i = 0; i < std::size_t(W) * H; ++i)
    for (int c = 0; c < 3; ++c) rgb[i * 3 + c] = opt.background[c];
  std::vector<double> zbuf(std::size_t(W) * H, std::numeric_limits<double>::infinity());
  if (coverage) coverage->assign(std::size_t(W) * H, 0);
  const Eigen::Index nf = mesh.F.rows();
  std::vector<Projected> pr(static_cast<std::size_t>(nf));
  const Eigen::Vector3d eye = cam.centre();
  for (Eigen::Index f = 0; f < nf; ++f) {
    Projected& q = pr[std::size_t(f)];
    q.ok = true;
    for (int k = 0; k < 3; ++k) {
      const Eigen::Vector3d v = mesh.V.row(mesh.F(f, k)).cast<double>().transpose();
      if (!cam.project(v, &q.p[k], &q.z[k]) || q.z[k] <= 1e-6) q.ok = false;
    }
  }
  parallel_chunks(std::size_t(H), 16, [&](std::size_t row0, std::size_t row1, std::size_t) {
    const int y0 = int(row0), y1 = int(row1);
    for (Eigen::Index f = 0; f < nf; ++f) {
      const Projected& q = pr[std::size_t(f)];
      if (!q.ok) continue;
      const double miny = std::min({q.p[0].y(), q.p[1].y(), q.p[2].y()});
      const double maxy = std::max({q.p[0].y(), q.p[1].y(), q.p[2].y()});
      const int ya = std::max(y0, int(std::ceil(miny))), yb = std::min(y1 - 1, int(std::floor(maxy)));
      if (ya > yb) continue;
      const double minx = std::min({q.p[0].x(), q.p[1].x(), q.p[2].x()});
      const double maxx = std::max({q.p[0].x(), q.p[1].x(), q.p[2].x()});
      const int xa = std::max(0, int(std::ceil(minx))), xb = std::min(W - 1, int(std::floor(maxx)));
      if (xa > xb) continue;
      const Eigen::Vector2d a = q.p[0], b = q.p[1], cc = q.p[2];
      const double area = (b.x() - a.x()) * (cc.y() - a.y()) - (b.y() - a.y()) * (cc.x() - a.x());
      if (std::abs(area) < 1e-12) continue;
      const Eigen::Vector3d v0 = mesh.V.row(mesh.F(f, 0)).cast<double>().transpose();
      const Eigen::Vector3d v1 = mesh.V.row(mesh.F(f, 1)).cast<double>().transpose();
      const Eigen::Vector3d v2 = mesh.V.row(mesh.F(f, 2)).cast<double>().transpose();
      Eigen::Vector3d n = (v1 - v0).cross(v2 - v0);
      const double nn = n.norm();
      if (nn > 0) n /= nn;
      const double shade_face = opt.shade ? 0.35 + 0.65 * std::abs(n.dot((v0 - eye).normalized())) : 1.0;
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) {
          const double w0 = ((b.x() - x) * (cc.y() - y) - (b.y() - y) * (cc.x() - x)) / area;
          const double w1 = ((cc.x() - x) * (a.y() - y) - (cc.y() - y) * (a.x() - x)) / area;
          const double w2 = 1.0 - w0 - w1;
          // a tiny tolerance: a pixel centre on an edge shared by two triangles must not fall between them
          // through rounding (either may draw it; the z-test settles ties)
          if (w0 < -1e-7 || w1 < -1e-7 || w2 < -1e-7) continue;
          // perspective-correct depth: 1/z interpolates linearly in the image
          const double iz = w0 / q.z[0] + w1 / q.z[1] + w2 / q.z[2];
          const double z = 1.0 / iz;
          const std::size_t pix = std::size_t(y) * W + x;
          if (z >= zbuf[pix]) continue;
          zbuf[pix] = z;
          const double p0 = w0 / q.z[0] * z, p1 = w1 / q.z[1] * z, p2 = w2 / q.z[2] * z;
          for (int ch = 0; ch < 3; ++ch) {
            double col = 0.6;
            if (mesh.has_colors())
              col = p0 * mesh.C(mesh.F(f, 0), ch) + p1 * mesh.C(mesh.F(f, 1), ch) + p2 * mesh.C(mesh.F(f, 2), ch);
            rgb[pix * 3 + ch] = float(col * shade_face);
          }
          if (coverage) (*coverage)[pix] = 1;
        }
    }
  });
  for (std::size_t i = 0; i < rgb.size(); ++i)
    img.data[i] = std::uint8_t(std::lround(std::clamp(rgb[i], 0.f, 1.f) * 255.f));
  return img;
}

}  // namespace mneu
