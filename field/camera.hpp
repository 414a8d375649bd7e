#pragma once
// field/camera.hpp: pinhole cameras as NeuS uses them, the rays they shoot, and camera rigs.
//
// Convention (NeuS, OpenCV): the camera frame has +x right, +y down, +z forward (the viewing direction);
// c2w maps camera coordinates to the scene's coordinates (NeuS space for every camera mneu renders or
// trains with; a dataset's world only in files). Pixel (px, py) is the integer index of column px,
// row py from the top-left; its ray goes through (px, py) itself, not through the pixel centre
// (px + 0.5, py + 0.5): NeuS's dataset loader does exactly this, and matching it is what lets an official
// checkpoint render the same image.
#include <Eigen/Core>
#include <vector>

namespace mneu {

struct Ray {
  Eigen::Vector3d origin;  // camera centre
  Eigen::Vector3d dir;     // unit length
};

struct Camera {
  int width = 0, height = 0;           // pixels
  double fx = 1, fy = 1, cx = 0, cy = 0;  // pixels; K = [fx 0 cx; 0 fy cy; 0 0 1]
  Eigen::Matrix4d c2w = Eigen::Matrix4d::Identity();  // camera-to-world, OpenCV axes, rigid

  // dir = R * normalize(((px - cx)/fx, (py - cy)/fy, 1)), origin = t, with c2w = [R t; 0 1].
  // NeuS normalizes in the camera frame and then rotates; R is orthonormal, so the order does not matter.
  Ray ray(double px, double py) const;

  Eigen::Matrix3d K() const;
  Eigen::Matrix4d w2c() const;  // rigid inverse of c2w: [R^T, -R^T t]
  Eigen::Vector3d centre() const { return c2w.block<3, 1>(0, 3); }
  Eigen::Vector3d forward() const { return c2w.block<3, 1>(0, 2); }  // +z of the camera in world
  // Pixel coordinates (same integer convention as ray()) of a world point and its depth along +z.
  // Returns false (and leaves outputs alone) for points at or behind the camera plane.
  bool project(const Eigen::Vector3d& world, Eigen::Vector2d* pixel, double* depth = nullptr) const;
};

// One ray per pixel, pixels in row-major order (index = py * width + px):
// rays #pixels x 6, columns origin xyz then unit direction xyz, in the camera's world (float, for the nets).
using RayBatch = Eigen::Matrix<float, Eigen::Dynamic, 6, Eigen::RowMajor>;
RayBatch camera_rays(const Camera& cam);

// A camera at `eye` looking at `target`, with `up` (world) pointing up in the image (-y of the camera).
// fx = fy = 0.5 * width / tan(0.5 * fov_x) (square pixels), cx = width / 2, cy = height / 2: the
// NeRF-synthetic intrinsics, so these cameras survive a round trip through transforms_*.json.
// If up is parallel to the viewing direction, world +y (or +x) is used instead, so that rigs passing
// over a pole still get a well-defined camera. Throws Error if eye == target or the size is not positive.
Camera look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target, const Eigen::Vector3d& up,
               int width, int height, double fov_x);

// The NeRF-synthetic pinhole: fx = fy = 0.5 * width / tan(0.5 * fov_x), principal point at the image
// centre, pose c2w.
Camera pinhole_camera(int width, int height, double fov_x, const Eigen::Matrix4d& c2w);

// k cameras on the circle of `radius` at `elevation_deg` above the xy plane (NeuS space, +z up),
// azimuths azimuth0_deg + 360 i / k, all looking at the origin with +z up.
std::vector<Camera> orbit_cameras(int k, double radius, double elevation_deg, int width, int height,
                                  double fov_x, double azimuth0_deg = 0);

// k cameras spread evenly over the sphere of `radius` (Fibonacci lattice: z_i = 1 - (2i + 1)/k,
// azimuth_i = i * golden angle + phase), all looking at the origin with +z up.
std::vector<Camera> sphere_cameras(int k, double radius, int width, int height, double fov_x,
                                   double phase = 0);

// NeRF-synthetic (Blender, OpenGL: +y up, -z forward) camera-to-world <-> OpenCV camera-to-world:
// negate the camera frame's y and z axes (columns 1 and 2). The map is its own inverse.
Eigen::Matrix4d opengl_to_opencv(const Eigen::Matrix4d& c2w_gl);
inline Eigen::Matrix4d opencv_to_opengl(const Eigen::Matrix4d& c2w_cv) { return opengl_to_opencv(c2w_cv); }

}  // namespace mneu
