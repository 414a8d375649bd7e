#include <mneu/field/camera.hpp>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>
#include <string>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

Ray Camera::ray(double px, double py) const {
  const Eigen::Vector3d d_cam = Eigen::Vector3d((px - cx) / fx, (py - cy) / fy, 1.0).normalized();
  return {c2w.block<3, 1>(0, 3), c2w.block<3, 3>(0, 0) * d_cam};
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

Eigen::Matrix4d Camera::w2c() const {
  const Eigen::Matrix3d rt = c2w.block<3, 3>(0, 0).transpose();
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = rt;
  m.block<3, 1>(0, 3) = -rt * c2w.block<3, 1>(0, 3);
  return m;
}

bool Camera::project(const Eigen::Vector3d& world, Eigen::Vector2d* pixel, double* depth) const {
  const Eigen::Vector3d xc = c2w.block<3, 3>(0, 0).transpose() * (world - c2w.block<3, 1>(0, 3));
  if (!(xc.z() > 0)) return false;
  if (pixel) *pixel = Eigen::Vector2d(fx * xc.x() / xc.z() + cx, fy * xc.y() / xc.z() + cy);
  if (depth) *depth = xc.z();
  return true;
}

RayBatch camera_rays(const Camera& cam) {
  if (cam.width <= 0 || cam.height <= 0)
    throw Error("camera_rays: camera size " + std::to_string(cam.width) + "x" + std::to_string(cam.height) +
                " is not positive");
  RayBatch rays(std::size_t(cam.width) * cam.height, 6);
  parallel_chunks(std::size_t(cam.height), 16, [&](std::size_t y0, std::size_t y1, std::size_t) {
    for (std::size_t y = y0; y < y1; ++y)
      for (int x = 0; x < cam.width; ++x) {
        const Ray r = cam.ray(double(x), double(y));
        const std::size_t i = y * std::size_t(cam.width) + std::size_t(x);
        rays.block<1, 3>(Eigen::Index(i), 0) = r.origin.cast<float>().transpose();
        rays.block<1, 3>(Eigen::Index(i), 3) = r.dir.cast<float>().transpose();
      }
  });
  return rays;
}

Camera look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up,
               int width, int height, double fov_x) {
  if (width <= 0 || height <= 0)
    throw Error("look_at: image size " + std::to_string(width) + "x" + std::to_string(height) + " is not positive");
  if (!(fov_x > 0 && fov_x < std::numbers::pi))
    throw Error("look_at: fov_x " + std::to_string(fov_x) + " rad is outside (0, pi)");
  const Eigen::Vector3d f = target - eye;
  if (!(f.norm() > 0)) throw Error("look_at: eye and target coincide");
  const Eigen::Vector3d z = f.normalized();
  // x (right) = z x up; when up is (nearly) along z any perpendicular will do, pick a world axis.
  Eigen::Vector3d x = z.cross(up);
  if (x.norm() < 1e-9 * up.norm()) x = z.cross(Eigen::Vector3d::UnitY());
  if (x.norm() < 1e-9) x = z.cross(Eigen::Vector3d::UnitX());
  x.normalize();
  const Eigen::Vector3d y = z.cross(x);  // down in the image; (x, y, z) is right-handed

  Eigen::Matrix4d c2w = Eigen::Matrix4d::Identity();
  c2w.block<3, 1>(0, 0) = x;
  c2w.block<3, 1>(0, 1) = y;
  c2w.block<3, 1>(0, 2) = z;
  c2w.block<3, 1>(0, 3) = eye;
  return pinhole_camera(width, height, fov_x, c2w);
}

Camera pinhole_camera(int width, int height, double fov_x, const Eigen::Matrix4d& c2w) {
  Camera c;
  c.width = width;
  c.height = height;
  c.fx = c.fy = 0.5 * width / std::tan(0.5 * fov_x);
  c.cx = 0.5 * width;
  c.cy = 0.5 * height;
  c.c2w = c2w;
  return c;
}

std::vector<Camera> orbit_cameras(int k, double radius, double elevation_deg, int width, int height,
                                  double fov_x, double azimuth0_deg) {
  if (k <= 0) throw Error("orbit_cameras: camera count " + std::to_string(k) + " is not positive");
  const double deg = std::numbers::pi / 180.0, el = elevation_deg * deg;
  std::vector<Camera> cams;
  cams.reserve(std::size_t(k));
  for (int i = 0; i < k; ++i) {
    const double az = azimuth0_deg * deg + 2.0 * std::numbers::pi * i / k;
    const Eigen::Vector3d eye =
        radius * Eigen::Vector3d(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    cams.push_back(look_at(eye, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ(), width, height, fov_x));
  }
  return cams;
}

std::vector<Camera> sphere_cameras(int k, double radius, int width, int height, double fov_x, double phase) {
  if (k <= 0) throw Error("sphere_cameras: camera count " + std::to_string(k) + " is not positive");
  // Fibonacci lattice: equal-area bands in z (Archimedes), azimuth advancing by the golden angle, so
  // neighbouring bands never line up and every k covers the sphere nearly uniformly.
  const double golden = std::numbers::pi * (3.0 - std::sqrt(5.0));
  std::vector<Camera> cams;
  cams.reserve(std::size_t(k));
  for (int i = 0; i < k; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / k, rxy = std::sqrt(std::max(0.0, 1.0 - z * z));
    const double az = phase + golden * i;
    const Eigen::Vector3d eye = radius * Eigen::Vector3d(rxy * std::cos(az), rxy * std::sin(az), z);
    cams.push_back(look_at(eye, Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitZ(), width, height, fov_x));
  }
  return cams;
}

Eigen::Matrix4d opengl_to_opencv(const Eigen::Matrix4d& c2w_gl) {
  Eigen::Matrix4d m = c2w_gl;
  m.col(1) = -c2w_gl.col(1);
  m.col(2) = -c2w_gl.col(2);
  return m;
}

}  // namespace mneu
