#pragma once
// field/scene.hpp: the built-in procedural scene (no download needed) and its exact renderer.
//
// Everything is in NeuS space (the object inside the unit sphere, sdf < 0 inside, +z up, lengths in
// NeuS units). The scene is a union of convex primitives whose ray intersections are closed-form, so
// render_scene_float is ground truth to rounding, not an approximation; the demo, the tests and
// training all use it.
//
// The default scene (ProceduralScene()), all radii <= 0.68 from the origin:
//   body    sphere   centre (0, 0, 0.05), radius 0.35
//   base    box      centre (0, 0, -0.38), half extents (0.32, 0.32, 0.12)  (sharp edges; overlaps the body)
//   handle  cylinder axis +x from x = 0.20 to 0.62 at (y, z) = (0, 0.08), radius 0.07 (flat caps)
//   knob    sphere   centre (-0.15, -0.15, 0.40), radius 0.10 (half sunk into the top of the body)
// Colour (albedo only, no lighting, view-independent, display RGB in [0,1]): a smooth 4-colour
// check pattern, see ProceduralScene::color.
#include <Eigen/Core>
#include <string>
#include <vector>

#include <mneu/core/image.hpp>
#include <mneu/field/camera.hpp>

namespace mneu {

// A convex primitive with an exact sdf and a closed-form ray interval.
struct Primitive {
  enum class Kind { Sphere, Box, Cylinder };
  Kind kind = Kind::Sphere;
  std::string name;
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  // sphere / box centre; cylinder: middle of the axis
  Eigen::Vector3d half = Eigen::Vector3d::Zero();    // box: half extents (axis-aligned)
  Eigen::Vector3d axis = Eigen::Vector3d::UnitZ();   // cylinder: unit axis direction
  double radius = 0;                                 // sphere, cylinder
  double half_length = 0;                            // cylinder: half of the axis length

  // Exact signed Euclidean distance; grad (if given) its gradient (unit length; at kinks and at the
  // centre one of the one-sided gradients).
  double sdf(const Eigen::Vector3d& p, Eigen::Vector3d* grad = nullptr) const;
  // The interval [t0, t1] of t (any sign) with o + t d inside the closed primitive; false if empty.
  // d need not be unit length.
  bool interval(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t0, double* t1) const;
};

Primitive make_sphere(std::string name, const Eigen::Vector3d& centre, double radius);
Primitive make_box(std::string name, const Eigen::Vector3d& centre, const Eigen::Vector3d& half);
// Capped cylinder from a to b.
Primitive make_cylinder(std::string name, const Eigen::Vector3d& a, const Eigen::Vector3d& b, double radius);

struct ProceduralScene {
  std::vector<Primitive> primitives;  // the union of these

  ProceduralScene();  // the default scene described above

  // min over primitives: the exact signed distance outside the union (distance to a union is the
  // smallest distance to its parts); inside it is a lower bound on the depth (|sdf| <= true depth)
  // wherever primitives overlap. Always 1-Lipschitz, zero exactly on the surface.
  double sdf(const Eigen::Vector3d& p) const;
  // Outward unit normal: the gradient of the primitive attaining the min (exact on each face).
  Eigen::Vector3d normal(const Eigen::Vector3d& p) const;
  // Painted albedo at p (display RGB in [0,1], all channels in [0.1, 0.9]); defined everywhere, meant
  // for surface points. A C1-smooth function of position only.
  Eigen::Vector3d color(const Eigen::Vector3d& p) const;
  // Nearest t > t_min where o + t d lies on the union's surface (entering from outside or, for an origin
  // inside, leaving it). Exact: each primitive's entry and exit are closed-form, and a candidate counts
  // only if no other primitive contains it strictly. t is in units of |d|. Returns false on a miss or a
  // zero d. `primitive` receives the index of the primitive hit. At most 64 primitives (Error beyond).
  bool intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t, double t_min = 0,
                 int* primitive = nullptr) const;
  // Radius of a ball around the origin holding the whole scene (from each primitive's extent).
  double bounding_radius() const;
};

// Float ground truth of one view: rgb (3 ch: albedo on hits, background elsewhere), depth (1 ch: ray
// distance |x - camera centre| in NeuS units, 0 on misses), mask (1 ch: 1 on hits, 0 elsewhere),
// normal (3 ch: outward unit normal in NeuS space, 0 on misses). Row-major, top row first.
struct SceneRender {
  ImageF rgb, depth, mask, normal;
};

// One ray per pixel through the integer pixel position (Camera::ray), no anti-aliasing, so every pixel
// is exactly hit or missed. Parallel over rows; the result does not depend on the thread count.
SceneRender render_scene_float(const ProceduralScene& scene, const Camera& cam, bool white_background);

// RGBA: colour = round(255 * albedo) on hits with alpha 255; background (255 or 0 in RGB) with alpha 0.
// If mask_out is given it receives the 1-channel mask (255 on hits, 0 elsewhere).
Image8 render_scene(const ProceduralScene& scene, const Camera& cam, bool white_background,
                    Image8* mask_out = nullptr);

}  // namespace mneu
