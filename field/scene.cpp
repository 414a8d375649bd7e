#include <mneu/field/scene.hpp>

#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>

namespace mneu {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr std::size_t kMaxPrimitives = 64;

double sign_of(double x) { return x < 0 ? -1.0 : 1.0; }

// Roots of a t^2 + 2 b t + c = 0 (note the 2 b), t0 <= t1; the stable form avoids cancellation when
// b^2 >> a c, which is every camera far from a small primitive.
bool quadratic(double a, double b, double c, double* t0, double* t1) {
  const double disc = b * b - a * c;
  if (disc < 0) return false;
  const double q = -(b + sign_of(b) * std::sqrt(disc));
  if (q == 0) {  // b == 0 and disc == 0: a double root at 0
    *t0 = *t1 = 0;
    return true;
  }
  double r0 = q / a, r1 = c / q;
  if (r0 > r1) std::swap(r0, r1);
  *t0 = r0;
  *t1 = r1;
  return true;
}

// Clip [lo, hi] to the slab lo_s <= o + t d <= hi_s of one coordinate.
bool clip_slab(double o, double d, double lo_s, double hi_s, double* lo, double* hi) {
  if (d == 0) return o >= lo_s && o <= hi_s;
  double ta = (lo_s - o) / d, tb = (hi_s - o) / d;
  if (ta > tb) std::swap(ta, tb);
  *lo = std::max(*lo, ta);
  *hi = std::min(*hi, tb);
  return *lo <= *hi;
}

// Exact sdf of the box |x| <= h (component-wise, N = 2 or 3) at q = |x| - h, with its gradient in q.
template <int N>
double box_sdf(const Eigen::Matrix<double, N, 1>& q, Eigen::Matrix<double, N, 1>* g) {
  const Eigen::Matrix<double, N, 1> out = q.cwiseMax(0.0);
  const double on = out.norm();
  Eigen::Index k;
  const double mx = q.maxCoeff(&k);
  if (g) {
    if (mx > 0) {
      *g = out / on;
    } else {
      g->setZero();
      (*g)[k] = 1.0;
    }
  }
  return on + std::min(mx, 0.0);
}

}  // namespace

namespace {
Primitive primitive(Primitive::Kind kind, std::string name, const Eigen::Vector3d& centre) {
  Primitive p;
  p.kind = kind;
  p.name = std::move(name);
  p.centre = centre;
  return p;
}
}  // namespace

Primitive make_sphere(std::string name, const Eigen::Vector3d& centre, double radius) {
  if (!(radius > 0)) throw Error("sphere '" + name + "': radius must be positive");
  Primitive p = primitive(Primitive::Kind::Sphere, std::move(name), centre);
  p.radius = radius;
  return p;
}

Primitive make_box(std::string name, const Eigen::Vector3d& centre, const Eigen::Vector3d& half) {
  if (!(half.minCoeff() > 0)) throw Error("box '" + name + "': half extents must be positive");
  Primitive p = primitive(Primitive::Kind::Box, std::move(name), centre);
  p.half = half;
  return p;
}

Primitive make_cylinder(std::string name, const Eigen::Vector3d& a, const Eigen::Vector3d& b, double radius) {
  if (!(radius > 0) || !((b - a).norm() > 0))
    throw Error("cylinder '" + name + "': radius and length must be positive");
  Primitive p = primitive(Primitive::Kind::Cylinder, std::move(name), 0.5 * (a + b));
  p.axis = (b - a).normalized();
  p.half_length = 0.5 * (b - a).norm();
  p.radius = radius;
  return p;
}

double Primitive::sdf(const Eigen::Vector3d& p, Eigen::Vector3d* grad) const {
  const Eigen::Vector3d w = p - centre;
  switch (kind) {
    case Kind::Sphere: {
      const double n = w.norm();
      if (grad) *grad = n > 0 ? Eigen::Vector3d(w / n) : Eigen::Vector3d::UnitZ();
      return n - radius;
    }
    case Kind::Box: {
      Eigen::Vector3d g;
      const double s = box_sdf<3>(w.cwiseAbs() - half, grad ? &g : nullptr);
      if (grad) *grad = Eigen::Vector3d(g[0] * sign_of(w.x()), g[1] * sign_of(w.y()), g[2] * sign_of(w.z()));
      return s;
    }
    case Kind::Cylinder: {
      // A 2-D box in (distance from the axis, |position along the axis|): exact for a capped cylinder.
      const double a = w.dot(axis);
      const Eigen::Vector3d rv = w - a * axis;
      const double rho = rv.norm();
      Eigen::Vector2d g;
      const double s = box_sdf<2>(Eigen::Vector2d(rho - radius, std::abs(a) - half_length), grad ? &g : nullptr);
      if (grad) {
        const Eigen::Vector3d e_rho = rho > 0 ? Eigen::Vector3d(rv / rho) : Eigen::Vector3d(axis.unitOrthogonal());
        *grad = g[0] * e_rho + g[1] * sign_of(a) * axis;
      }
      return s;
    }
  }
  return kInf;
}

bool Primitive::interval(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t0, double* t1) const {
  const Eigen::Vector3d w = o - centre;
  double lo = -kInf, hi = kInf;
  switch (kind) {
    case Kind::Sphere:
      if (!quadratic(d.dot(d), w.dot(d), w.dot(w) - radius * radius, &lo, &hi)) return false;
      break;
    case Kind::Box:
      for (int i = 0; i < 3; ++i)
        if (!clip_slab(w[i], d[i], -half[i], half[i], &lo, &hi)) return false;
      break;
    case Kind::Cylinder: {
      const double wa = w.dot(axis), da = d.dot(axis);
      const Eigen::Vector3d wp = w - wa * axis, dp = d - da * axis;
      const double a = dp.dot(dp), c = wp.dot(wp) - radius * radius;
      if (a > 1e-30 * d.dot(d)) {
        if (!quadratic(a, wp.dot(dp), c, &lo, &hi)) return false;
      } else if (c > 0) {  // parallel to the axis, outside the infinite cylinder
        return false;
      }
      if (!clip_slab(wa, da, -half_length, half_length, &lo, &hi)) return false;
      break;
    }
  }
  *t0 = lo;
  *t1 = hi;
  return true;
}

ProceduralScene::ProceduralScene() {
  primitives.push_back(make_sphere("body", {0, 0, 0.05}, 0.35));
  primitives.push_back(make_box("base", {0, 0, -0.38}, {0.32, 0.32, 0.12}));
  primitives.push_back(make_cylinder("handle", {0.20, 0, 0.08}, {0.62, 0, 0.08}, 0.07));
  primitives.push_back(make_sphere("knob", {-0.15, -0.15, 0.40}, 0.10));
}

double ProceduralScene::sdf(const Eigen::Vector3d& p) const {
  double s = kInf;
  for (const Primitive& q : primitives) s = std::min(s, q.sdf(p));
  return s;
}

Eigen::Vector3d ProceduralScene::normal(const Eigen::Vector3d& p) const {
  double best = kInf;
  Eigen::Vector3d n = Eigen::Vector3d::UnitZ(), g;
  for (const Primitive& q : primitives) {
    const double s = q.sdf(p, &g);
    if (s < best) {
      best = s;
      n = g;
    }
  }
  return n;
}

Eigen::Vector3d ProceduralScene::color(const Eigen::Vector3d& p) const {
  // Two soft stripe fields, bands in height (period 0.25) and diagonal bands across x and y
  // (period 0.3), blended bilinearly between four colours: a check pattern that shows on every
  // primitive, with C1 transitions about 0.05 wide that the colour network can fit.
  auto stripe = [](double s) {
    const double x = std::clamp((std::sin(2.0 * std::numbers::pi * s) + 0.6) / 1.2, 0.0, 1.0);
    return x * x * (3.0 - 2.0 * x);
  };
  const double u = stripe(p.z() / 0.25), v = stripe((p.x() - 0.5 * p.y()) / 0.3);
  const Eigen::Vector3d c00(0.80, 0.30, 0.20), c10(0.90, 0.80, 0.30);  // terracotta, sand
  const Eigen::Vector3d c01(0.15, 0.55, 0.60), c11(0.30, 0.25, 0.75);  // teal, violet
  return (1 - v) * ((1 - u) * c00 + u * c10) + v * ((1 - u) * c01 + u * c11);
}

bool ProceduralScene::intersect(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t, double t_min,
                                int* primitive) const {
  // Fixed-size scratch: intersect runs once per pixel and must not allocate.
  const std::size_t n = primitives.size();
  if (n > kMaxPrimitives)
    throw Error("ProceduralScene::intersect: " + std::to_string(n) + " primitives, at most " +
                std::to_string(kMaxPrimitives) + " supported");
  std::array<double, kMaxPrimitives> t0, t1;
  std::array<bool, kMaxPrimitives> ok;
  if (!(d.squaredNorm() > 0)) return false;
  for (std::size_t i = 0; i < n; ++i) ok[i] = primitives[i].interval(o, d, &t0[i], &t1[i]);
  // A candidate (entry or exit of one primitive) lies on the union's surface unless another primitive
  // contains it strictly; the tolerance keeps points shared by two surfaces (seams) on the surface.
  auto on_surface = [&](std::size_t i, double tc) {
    const double eps = 1e-12 * (1.0 + std::abs(tc));
    for (std::size_t j = 0; j < n; ++j)
      if (j != i && ok[j] && t0[j] < tc - eps && tc + eps < t1[j]) return false;
    return true;
  };
  double best = kInf;
  int best_i = -1;
  for (std::size_t i = 0; i < n; ++i) {
    if (!ok[i]) continue;
    for (double tc : {t0[i], t1[i]})
      if (tc > t_min && tc < best && std::isfinite(tc) && on_surface(i, tc)) {
        best = tc;
        best_i = int(i);
      }
  }
  if (best_i < 0) return false;
  *t = best;
  if (primitive) *primitive = best_i;
  return true;
}

double ProceduralScene::bounding_radius() const {
  double r = 0;
  for (const Primitive& q : primitives) {
    switch (q.kind) {
      case Primitive::Kind::Sphere: r = std::max(r, q.centre.norm() + q.radius); break;
      case Primitive::Kind::Box: r = std::max(r, (q.centre.cwiseAbs() + q.half).norm()); break;
      case Primitive::Kind::Cylinder:
        r = std::max(r, q.centre.norm() + std::hypot(q.half_length, q.radius));
        break;
    }
  }
  return r;
}

namespace {

struct PixelHit {
  bool hit = false;
  double t = 0;
  Eigen::Vector3d albedo = Eigen::Vector3d::Zero(), normal = Eigen::Vector3d::Zero();
};

PixelHit trace_pixel(const ProceduralScene& scene, const Camera& cam, int x, int y) {
  const Ray r = cam.ray(double(x), double(y));
  PixelHit h;
  int prim = -1;
  if (!scene.intersect(r.origin, r.dir, &h.t, 0.0, &prim)) return h;
  const Eigen::Vector3d p = r.origin + h.t * r.dir;
  h.hit = true;
  h.albedo = scene.color(p);
  scene.primitives[std::size_t(prim)].sdf(p, &h.normal);  // the face actually hit, not the argmin
  return h;
}

void check_camera(const Camera& cam) {
  if (cam.width <= 0 || cam.height <= 0)
    throw Error("render_scene: camera size " + std::to_string(cam.width) + "x" + std::to_string(cam.height) +
                " is not positive");
}

constexpr std::size_t kRowsPerChunk = 8;

}  // namespace

SceneRender render_scene_float(const ProceduralScene& scene, const Camera& cam, bool white_background) {
  check_camera(cam);
  const int w = cam.width, h = cam.height;
  const std::size_t np = std::size_t(w) * h;
  SceneRender out;
  out.rgb = {w, h, 3, std::vector<float>(np * 3)};
  out.depth = {w, h, 1, std::vector<float>(np)};
  out.mask = {w, h, 1, std::vector<float>(np)};
  out.normal = {w, h, 3, std::vector<float>(np * 3)};
  const float bg = white_background ? 1.0f : 0.0f;
  parallel_chunks(std::size_t(h), kRowsPerChunk, [&](std::size_t y0, std::size_t y1, std::size_t) {
    for (std::size_t y = y0; y < y1; ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = y * std::size_t(w) + std::size_t(x);
        const PixelHit ph = trace_pixel(scene, cam, x, int(y));
        for (int c = 0; c < 3; ++c) {
          out.rgb.data[i * 3 + c] = ph.hit ? float(ph.albedo[c]) : bg;
          out.normal.data[i * 3 + c] = float(ph.normal[c]);
        }
        out.depth.data[i] = float(ph.t);
        out.mask.data[i] = ph.hit ? 1.0f : 0.0f;
      }
  });
  return out;
}

Image8 render_scene(const ProceduralScene& scene, const Camera& cam, bool white_background, Image8* mask_out) {
  check_camera(cam);
  const int w = cam.width, h = cam.height;
  const std::size_t np = std::size_t(w) * h;
  Image8 img{w, h, 4, std::vector<std::uint8_t>(np * 4)};
  Image8 mask{w, h, 1, std::vector<std::uint8_t>(np)};
  const std::uint8_t bg = white_background ? 255 : 0;
  parallel_chunks(std::size_t(h), kRowsPerChunk, [&](std::size_t y0, std::size_t y1, std::size_t) {
    for (std::size_t y = y0; y < y1; ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = y * std::size_t(w) + std::size_t(x);
        const PixelHit ph = trace_pixel(scene, cam, x, int(y));
        for (int c = 0; c < 3; ++c)
          img.data[i * 4 + c] =
              ph.hit ? std::uint8_t(std::lround(std::clamp(ph.albedo[c], 0.0, 1.0) * 255.0)) : bg;
        img.data[i * 4 + 3] = mask.data[i] = ph.hit ? 255 : 0;
      }
  });
  if (mask_out) *mask_out = std::move(mask);
  return img;
}

}  // namespace mneu
