#include <mneu/optim/metrics.hpp>

#include <cmath>
#include <map>
#include <tuple>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/mesh/sample.hpp>

namespace mneu::optim {

using Eigen::Index;

SurfaceChamfer surface_chamfer(const Mesh& a, const Mesh& b, std::int64_t samples, std::uint64_t seed) {
  if (samples < 1) throw Error("surface_chamfer: samples must be >= 1");
  auto one_way = [&](const Mesh& from, const Mesh& to, std::uint64_t s) {
    const Tensorf P = sample_surface(from, samples, s);
    const auto cp = closest_surface_points(to, P);
    double sum = 0;
    for (const auto& c : cp) sum += double(c.d2);  // in sample order: the same for any thread count
    return sum / double(cp.size());
  };
  SurfaceChamfer c;
  c.a_to_b = one_way(a, b, seed);
  c.b_to_a = one_way(b, a, seed + 1);
  return c;
}

Tensorf edit_region_points(const Mesh& source, const Mesh& target, const EditDiff& diff) {
  std::vector<Eigen::Vector3f> pts;
  for (std::size_t i = 0; i < diff.target.size() && Index(i) < target.V.rows(); ++i)
    if (diff.target[i] != TargetLabel::Unchanged || (i < diff.painted.size() && diff.painted[i]))
      pts.push_back(target.V.row(Index(i)).transpose());
  for (std::size_t i = 0; i < diff.source.size() && Index(i) < source.V.rows(); ++i)
    if (diff.source[i] != SourceLabel::Unchanged) pts.push_back(source.V.row(Index(i)).transpose());
  Tensorf P(Index(pts.size()), 3);
  for (std::size_t i = 0; i < pts.size(); ++i) P.row(Index(i)) = pts[i].transpose();
  return P;
}

std::vector<std::uint8_t> rays_near_points(const Tensorf& rays, const Tensorf& points, float margin) {
  if (rays.cols() != 6 || (points.rows() > 0 && points.cols() != 3))
    throw Error("rays_near_points: rays N x 6 and points M x 3 expected");
  if (!(margin > 0)) throw Error("rays_near_points: margin must be > 0");
  std::vector<std::uint8_t> near(std::size_t(rays.rows()), 0);
  if (points.rows() == 0) return near;
  // Merge points on a grid of h = margin / 4: one representative (the cell centre) per occupied cell.
  const double h = margin / 4.0;
  std::map<std::tuple<long, long, long>, int> cells;
  for (Index i = 0; i < points.rows(); ++i) {
    if (!points.row(i).allFinite()) throw Error("rays_near_points: point " + std::to_string(i) + " is not finite");
    cells.emplace(std::make_tuple(long(std::floor(points(i, 0) / h)), long(std::floor(points(i, 1) / h)),
                                  long(std::floor(points(i, 2) / h))),
                  0);
  }
  std::vector<Eigen::Vector3d> rep;
  rep.reserve(cells.size());
  for (const auto& [c, unused] : cells)
    rep.emplace_back((double(std::get<0>(c)) + 0.5) * h, (double(std::get<1>(c)) + 0.5) * h, (double(std::get<2>(c)) + 0.5) * h);
  const double reach = double(margin) + 0.5 * std::sqrt(3.0) * h, reach2 = reach * reach;
  parallel_chunks(std::size_t(rays.rows()), 256, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t r = b; r < e; ++r) {
      const Eigen::Vector3d o = rays.row(Index(r)).head<3>().transpose().cast<double>();
      Eigen::Vector3d d = rays.row(Index(r)).tail<3>().transpose().cast<double>();
      const double dn = d.norm();
      if (!(dn > 0)) continue;
      d /= dn;
      for (const Eigen::Vector3d& p : rep) {
        const Eigen::Vector3d q = p - o;
        const double t = std::max(0.0, q.dot(d));
        if ((q - t * d).squaredNorm() <= reach2) {
          near[r] = 1;
          break;
        }
      }
    }
  });
  return near;
}

PreservationReport preservation_psnr(const NeusModel& source, const NeusModel& edited, const Tensorf& region,
                                     const PreservationOptions& opt) {
  if (opt.views < 1 || opt.width < 1 || opt.height < 1) throw Error("preservation: views and size must be positive");
  PreservationReport rep;
  rep.views = opt.views;
  rep.width = opt.width;
  rep.height = opt.height;
  rep.radius = opt.radius;
  rep.margin = opt.margin;
  rep.region_points = region.rows();
  double se = 0, se_obj = 0;
  for (const Camera& cam : sphere_cameras(opt.views, opt.radius, opt.width, opt.height, opt.fov_x, 0.3)) {
    const Tensorf rays(camera_rays(cam));
    const std::vector<std::uint8_t> near = rays_near_points(rays, region, opt.margin);
    std::vector<Index> keep;
    for (std::size_t i = 0; i < near.size(); ++i)
      if (!near[i]) keep.push_back(Index(i));
    rep.pixels_total += rays.rows();
    if (keep.empty()) continue;
    Tensorf kr(Index(keep.size()), 6);
    for (std::size_t i = 0; i < keep.size(); ++i) kr.row(Index(i)) = rays.row(keep[i]);
    const RenderResult ra = render_rays(source, kr, opt.render), rb = render_rays(edited, kr, opt.render);
    se += (ra.rgb - rb.rgb).cast<double>().squaredNorm();
    for (Index i = 0; i < kr.rows(); ++i)
      if (ra.weight_sum(i, 0) > 0.5f || rb.weight_sum(i, 0) > 0.5f) {
        se_obj += (ra.rgb.row(i) - rb.rgb.row(i)).cast<double>().squaredNorm();
        ++rep.object_pixels_kept;
      }
    rep.pixels_kept += Index(keep.size());
  }
  if (rep.pixels_kept == 0) throw Error("preservation: every pixel's ray comes near the edited region; no pixel to compare");
  rep.mse = se / (3.0 * double(rep.pixels_kept));
  auto psnr = [](double mse) { return mse > 1e-10 ? std::min(100.0, -10.0 * std::log10(mse)) : 100.0; };
  rep.psnr = psnr(rep.mse);
  if (rep.object_pixels_kept > 0) rep.object_psnr = psnr(se_obj / (3.0 * double(rep.object_pixels_kept)));
  return rep;
}

}  // namespace mneu::optim
