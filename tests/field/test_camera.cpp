#include <doctest/doctest.h>

#include <Eigen/Geometry>
#include <cmath>
#include <numbers>

#include <mneu/core/error.hpp>
#include <mneu/field/camera.hpp>

namespace test_camera {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

constexpr double kPi = std::numbers::pi;

namespace {
Eigen::Matrix4d rigid(const Eigen::Matrix3d& r, const Eigen::Vector3d& t) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = r;
  m.block<3, 1>(0, 3) = t;
  return m;
}
Eigen::Matrix3d some_rotation() {
  return (Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()) * Eigen::AngleAxisd(-0.4, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}
}  // namespace

TEST_CASE("ray through the principal point is the camera's +z axis in world") {
  Camera c;
  c.width = 64;
  c.height = 48;
  c.fx = 70;
  c.fy = 75;
  c.cx = 31;
  c.cy = 22;
  c.c2w = rigid(some_rotation(), {0.3, -1.2, 2.5});
  const Ray r = c.ray(31, 22);
  CHECK((r.dir - c.c2w.block<3, 1>(0, 2)).norm() < 1e-15);
  CHECK((r.origin - Eigen::Vector3d(0.3, -1.2, 2.5)).norm() == 0);
}

TEST_CASE("a known pixel maps to the expected direction, integer pixel positions without +0.5") {
  Camera c;
  c.width = 200;
  c.height = 300;
  c.fx = 100;
  c.fy = 200;
  c.cx = 50;
  c.cy = 40;
  // Pixel (150, 240): ((150-50)/100, (240-40)/200, 1) = (1, 1, 1).
  Ray r = c.ray(150, 240);
  CHECK((r.dir - Eigen::Vector3d(1, 1, 1).normalized()).norm() < 1e-15);
  // Rotated camera: the same camera-frame direction, rotated.
  const Eigen::Matrix3d rot = some_rotation();
  c.c2w = rigid(rot, {1, 2, 3});
  r = c.ray(150, 240);
  CHECK((r.dir - rot * Eigen::Vector3d(1, 1, 1).normalized()).norm() < 1e-15);
  CHECK(std::abs(r.dir.norm() - 1) < 1e-15);
  // Pixel (0, 0) sits at (-cx/fx, -cy/fy): a half-pixel shift would change it.
  r = c.ray(0, 0);
  CHECK((r.dir - rot * Eigen::Vector3d(-0.5, -0.2, 1).normalized()).norm() < 1e-15);
}

TEST_CASE("camera_rays lists every pixel row-major with the rays of Camera::ray") {
  Camera c = look_at({1.5, -2, 0.7}, {0, 0, 0}, {0, 0, 1}, 9, 5, 0.8);
  const RayBatch rays = camera_rays(c);
  REQUIRE(rays.rows() == 45);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 9; ++x) {
      const Ray r = c.ray(x, y);
      const auto row = rays.row(y * 9 + x);
      CHECK((row.head<3>().transpose().cast<double>() - r.origin).norm() < 1e-6);
      CHECK((row.tail<3>().transpose().cast<double>() - r.dir).norm() < 1e-6);
    }
}

TEST_CASE("OpenGL to OpenCV conversion flips the camera's y and z axes and is an involution") {
  const Eigen::Matrix4d gl = rigid(some_rotation(), {0.5, 4, -1});
  const Eigen::Matrix4d cv = opengl_to_opencv(gl);
  CHECK(cv.col(0) == gl.col(0));
  CHECK(cv.col(1) == -gl.col(1));
  CHECK(cv.col(2) == -gl.col(2));
  CHECK(cv.col(3) == gl.col(3));
  CHECK(opencv_to_opengl(cv) == gl);
  // An OpenGL camera looks down its -z: the OpenCV ray through the principal point goes there.
  Camera c;
  c.width = c.height = 10;
  c.fx = c.fy = 10;
  c.cx = c.cy = 5;
  c.c2w = cv;
  CHECK((c.ray(5, 5).dir + gl.block<3, 1>(0, 2)).norm() < 1e-15);
  // OpenGL +y is up: the top row of the image (smaller py) lies towards +y_gl.
  CHECK(c.ray(5, 0).dir.dot(gl.block<3, 1>(0, 1)) > 0);
}

TEST_CASE("look_at puts the target at the principal point and up at the top of the image") {
  const Eigen::Vector3d eye(2, -1, 1.5), target(0.1, 0.2, -0.3), up(0, 0, 1);
  const Camera c = look_at(eye, target, up, 80, 60, 0.9);
  CHECK(c.fx == doctest::Approx(40 / std::tan(0.45)));
  CHECK(c.fy == c.fx);
  // Project with K and w2c.
  const Eigen::Vector4d xc = c.w2c() * target.homogeneous();
  const Eigen::Vector3d uvw = c.K() * xc.head<3>();
  CHECK(std::abs(uvw.x() / uvw.z() - 40) < 1e-12);
  CHECK(std::abs(uvw.y() / uvw.z() - 30) < 1e-12);
  CHECK(xc.z() == doctest::Approx((target - eye).norm()));
  // The rotation is orthonormal and right-handed.
  const Eigen::Matrix3d r = c.c2w.block<3, 3>(0, 0);
  CHECK((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() < 1e-14);
  CHECK(r.determinant() == doctest::Approx(1));
  Eigen::Vector2d px;
  REQUIRE(c.project(target + 0.1 * up, &px));
  CHECK(px.y() < 30);
  CHECK(std::abs(px.x() - 40) < 1e-9);
  // Looking straight down the up vector still gives a rigid camera.
  const Camera d = look_at({0, 0, 3}, {0, 0, 0}, up, 8, 8, 0.9);
  CHECK((d.forward() - Eigen::Vector3d(0, 0, -1)).norm() < 1e-15);
  CHECK(d.c2w.block<3, 3>(0, 0).determinant() == doctest::Approx(1));
  CHECK_THROWS_AS(look_at(eye, eye, up, 8, 8, 0.9), Error);
}

TEST_CASE("orbit cameras sit on the circle at the elevation, all looking at the origin") {
  const auto cams = orbit_cameras(12, 2.5, 30, 16, 16, 0.9, 10);
  REQUIRE(cams.size() == 12);
  for (const Camera& c : cams) {
    CHECK(c.centre().norm() == doctest::Approx(2.5));
    CHECK(c.centre().z() == doctest::Approx(2.5 * 0.5));
    Eigen::Vector2d px;
    REQUIRE(c.project(Eigen::Vector3d::Zero(), &px));
    CHECK((px - Eigen::Vector2d(8, 8)).norm() < 1e-9);
  }
  // Consecutive azimuths differ by 30 degrees; the first at 10 degrees.
  CHECK(std::atan2(cams[0].centre().y(), cams[0].centre().x()) == doctest::Approx(10 * kPi / 180));
  CHECK((cams[0].centre().dot(cams[1].centre()) - 2.5 * 2.5 * 0.25) / (2.5 * 2.5 * 0.75) ==
        doctest::Approx(std::cos(kPi / 6)));
}

TEST_CASE("sphere cameras cover the sphere evenly and look at the origin") {
  const int k = 100;
  const auto cams = sphere_cameras(k, 3.0, 16, 16, 0.9);
  REQUIRE(cams.size() == std::size_t(k));
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int upper = 0;
  double min_gap = 1e9;
  for (int i = 0; i < k; ++i) {
    const Camera& c = cams[std::size_t(i)];
    CHECK(c.centre().norm() == doctest::Approx(3.0));
    CHECK((c.forward() + c.centre().normalized()).norm() < 1e-12);
    mean += c.centre() / k;
    upper += c.centre().z() > 0;
    for (int j = 0; j < i; ++j) min_gap = std::min(min_gap, (c.centre() - cams[std::size_t(j)].centre()).norm());
  }
  CHECK(mean.norm() < 0.05 * 3.0);
  CHECK(upper == k / 2);
  // Even spread: no two cameras closer than half the spacing of a uniform lattice (sqrt(4 pi / k) r).
  CHECK(min_gap > 0.5 * std::sqrt(4 * kPi / k) * 3.0);
}

}  // namespace test_camera
