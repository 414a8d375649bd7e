// Tests of extract/motion.hpp (the posed -> source warp) and of rendering by bending (field/render.hpp with
// RenderOptions::warp): a rigid move of a part and of the whole mesh, at low resolution.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <random>

#include <Eigen/Dense>
#include <Eigen/Geometry>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/scene.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/extract/motion.hpp>

namespace test_motion {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Matrix3d;
using Eigen::Vector3d;

namespace {

// The procedural scene's surface by marching tets on its exact sdf (n nodes per axis over [-0.8, 0.8]^3).
Mesh scene_mesh(int n = 40) {
  const ProceduralScene scene;
  const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-0.8f), Eigen::Vector3f::Constant(0.8f));
  std::vector<float> v(std::size_t(g.num_nodes()));
  for (std::int64_t i = 0; i < g.num_nodes(); ++i) v[std::size_t(i)] = float(scene.sdf(g.node(i).cast<double>()));
  const MarchingTetsResult r = marching_tets(g, v.data());
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  return m;
}

Mesh transformed(const Mesh& m, const Matrix3d& A, const Vector3d& t) {
  Mesh o = m;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Vector3d p = A * m.V.row(i).transpose().cast<double>() + t;
    o.V.row(i) = p.cast<float>().transpose();
  }
  return o;
}

// Random points within `band` of the mesh's vertices (jittered vertices).
std::vector<Vector3d> near_points(const Mesh& m, int count, double band, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<Eigen::Index> pick(0, m.V.rows() - 1);
  std::uniform_real_distribution<double> u(-band, band);
  std::vector<Vector3d> out;
  for (int i = 0; i < count; ++i) {
    const Vector3d p = m.V.row(pick(rng)).transpose().cast<double>();
    out.push_back(p + Vector3d(u(rng), u(rng), u(rng)));
  }
  return out;
}

// Rotation of the handle of the procedural scene (x > x0) about the y axis through (x0, 0, 0.08), the
// angle ramping smoothly from 0 at x0 to `deg` at x0 + ramp: an armature bend.
Vector3d bend(const Vector3d& p, double deg, double x0 = 0.36, double ramp = 0.06) {
  if (p.x() <= x0) return p;
  const double t = std::min(1.0, (p.x() - x0) / ramp), s = t * t * (3 - 2 * t);
  const double a = -deg * M_PI / 180.0 * s;
  const Vector3d c(x0, 0, 0.08);
  return c + Eigen::AngleAxisd(a, Vector3d::UnitY()).toRotationMatrix() * (p - c);
}

Mesh bent(const Mesh& m, double deg) {
  Mesh o = m;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) o.V.row(i) = bend(m.V.row(i).transpose().cast<double>(), deg).cast<float>().transpose();
  return o;
}

}  // namespace

TEST_CASE("motion warp: an affine motion of the whole mesh is reproduced exactly, with its Jacobian") {
  const Mesh src = scene_mesh();
  Matrix3d L;
  L << 1.1, 0.2, -0.05, 0.0, 0.9, 0.1, 0.15, -0.1, 1.05;  // shear and anisotropic scale
  const Matrix3d R = Eigen::AngleAxisd(0.7, Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  for (const Matrix3d& A : {Matrix3d(R), Matrix3d(L * R)}) {
    const Vector3d t(0.05, -0.1, 0.08);
    const Mesh posed = transformed(src, A, t);
    const MotionWarp w(src, posed);
    const Matrix3d Ai = A.inverse();
    double err = 0, jerr = 0;
    int warped = 0;
    for (const Vector3d& x : near_points(posed, 400, 0.2 * w.shell(), 1)) {
      const MotionWarp::Point p = w.eval(x, true);
      CHECK_FALSE(p.empty);
      err = std::max(err, (p.w - Ai * (x - t)).norm());
      jerr = std::max(jerr, (p.J - Ai).norm());
      ++warped;
    }
    CHECK(warped == 400);
    CHECK(err < 1e-5);   // float vertex coordinates: rounding of about 1e-7 of the size
    CHECK(jerr < 5e-4);  // float vertex coordinates through a least-squares fit; the compiler's rounding varies (clang: 1.6e-4)
  }
}

TEST_CASE("motion warp: a rigid motion keeps points inside the posed object exact, and is the identity far away") {
  const Mesh src = scene_mesh();
  const Matrix3d R = Eigen::AngleAxisd(0.4, Vector3d::UnitZ()).toRotationMatrix();
  const Vector3d t(0.1, 0, 0);
  const Mesh posed = transformed(src, R, t);
  MotionOptions mo;
  mo.shell = 0.15;  // narrower than the default (4 x the displacement), so that "far" is inside the box
  const MotionWarp w(src, posed, mo);
  // Deep inside the posed body (its sphere centre moved by the motion) the MLS map is still the motion.
  const Vector3d inside = R * Vector3d(0, 0, 0.05) + t;
  const MotionWarp::Point pi = w.eval(inside, true);
  CHECK((pi.w - Vector3d(0, 0, 0.05)).norm() < 1e-5);
  CHECK(pi.posed_sd < 0);
  // Far from both meshes: exactly the identity, J = I, not empty.
  for (const Vector3d& x : {Vector3d(0, 0, 0.95), Vector3d(-0.9, 0.1, 0.2), Vector3d(0.3, -0.9, -0.5)}) {
    const MotionWarp::Point p = w.eval(x, true);
    CHECK(p.posed_sd > w.shell());
    CHECK(p.w == x);
    CHECK(p.J == Matrix3d::Identity());
    CHECK_FALSE(p.empty);
  }
}

TEST_CASE("motion warp: the analytic Jacobian agrees with central differences of the warp") {
  const Mesh src = scene_mesh();
  const Mesh posed = bent(src, 40);
  const MotionWarp w(src, posed);
  // Points around the moved handle, including the blend band (r/2 .. r from the posed surface).
  Mesh handle;
  std::vector<Eigen::Index> hv;
  for (Eigen::Index i = 0; i < posed.V.rows(); ++i)
    if (src.V(i, 0) > 0.3f) hv.push_back(i);
  handle.V.resize(Eigen::Index(hv.size()), 3);
  for (std::size_t i = 0; i < hv.size(); ++i) handle.V.row(Eigen::Index(i)) = posed.V.row(hv[i]);
  const double h = 1e-6;
  int n = 0, good = 0, banded = 0;
  double worst_good = 0;
  for (const Vector3d& x : near_points(handle, 300, w.shell(), 7)) {
    const MotionWarp::Point p = w.eval(x, true);
    if (p.empty) continue;
    Matrix3d Jfd;
    for (int j = 0; j < 3; ++j)
      Jfd.col(j) = (w.eval(x + h * Vector3d::Unit(j), false).w - w.eval(x - h * Vector3d::Unit(j), false).w) / (2 * h);
    const double e = (Jfd - p.J).norm() / std::max(1.0, p.J.norm());
    ++n;
    if (p.posed_sd > 0.5 * w.shell() && p.posed_sd < w.shell()) ++banded;
    if (e < 1e-4) {
      ++good;
      worst_good = std::max(worst_good, e);
    }
  }
  MESSAGE("jacobian check: " << good << " / " << n << " within 1e-4, " << banded << " in the blend band");
  CHECK(n > 200);
  CHECK(banded > 10);
  // The warp is smooth except where the K-th neighbour or the closest triangle changes (measure zero):
  // a difference across such a seam is the only way a point can disagree.
  CHECK(good >= int(0.97 * n));
}

TEST_CASE("motion warp: continuous along lines crossing the surface, the blend band and the ghost border") {
  const Mesh src = scene_mesh();
  const Mesh posed = bent(src, 40);
  const MotionWarp w(src, posed);
  // A line through the moved handle and out: steps of 1e-4, the image may move by at most a few steps
  // per step (the warp is Lipschitz).
  for (const Vector3d& dir : {Vector3d(0, 0, 1), Vector3d(0, 1, 0), Vector3d(1, 0, 0)}) {
    const Vector3d a = bend(Vector3d(0.5, 0, 0.08), 40) - 0.3 * dir;
    Vector3d prev = w.eval(a, false).w;
    double worst = 0;
    for (int i = 1; i <= 6000; ++i) {
      const Vector3d x = a + dir * (1e-4 * i);
      const Vector3d cur = w.eval(x, false).w;
      worst = std::max(worst, (cur - prev).norm() / 1e-4);
      prev = cur;
    }
    CHECK(worst < 20);
  }
}

TEST_CASE("motion warp: no ghost where the object was, and the moved object maps back") {
  const Mesh src = scene_mesh();
  const Mesh posed = bent(src, 60);
  const MotionWarp w(src, posed);
  // The handle's old axis (x in [0.45, 0.62], z = 0.08) lies inside the source handle. Away from the
  // posed surface no point of it may show the old handle: it is empty, or its image lies outside the
  // source object about as far from its surface as the point is from the posed one. Beyond the shell
  // the warp is the identity, which would land inside the old handle: those points must be empty.
  int away = 0, beyond = 0, beyond_empty = 0;
  for (double x = 0.45; x <= 0.62; x += 0.005) {
    const Vector3d p(x, 0, 0.08);
    const MotionWarp::Point q = w.eval(p, false);
    if (q.posed_sd < 0.03) continue;
    ++away;
    CHECK((q.empty || w.source_distance().signed_distance(q.w) >= 0.5 * q.posed_sd));
    if (q.posed_sd >= w.shell()) {
      ++beyond;
      if (q.empty) ++beyond_empty;
    }
  }
  CHECK(away >= 10);
  CHECK(beyond >= 2);
  CHECK(beyond_empty == beyond);
  // Points on the bent handle's axis beyond the bend map back onto the source axis (the field's handle).
  for (double x = 0.5; x <= 0.6; x += 0.05) {
    const MotionWarp::Point q = w.eval(bend(Vector3d(x, 0, 0.08), 60), false);
    CHECK_FALSE(q.empty);
    CHECK((q.w - Vector3d(x, 0, 0.08)).norm() < 1e-3);
  }
  // The unmoved body is mapped to itself exactly.
  const MotionWarp::Point b = w.eval(Vector3d(-0.2, 0.1, 0.3), true);
  CHECK((b.w - Vector3d(-0.2, 0.1, 0.3)).norm() < 1e-9);
  CHECK((b.J - Matrix3d::Identity()).norm() < 1e-6);
  // A whole-object translation: the old place is empty, the new place shows the object.
  const Mesh moved = transformed(src, Matrix3d::Identity(), Vector3d(0, 0, 1.5));
  const MotionWarp wm(src, moved);
  // The old body centre (deep inside the source) and a point of the old surface: empty, or mapped to
  // where the source has nothing.
  for (const Vector3d& x : {Vector3d(0, 0, 0.05), Vector3d(0, 0, 0.40)}) {
    const MotionWarp::Point q = wm.eval(x, false);
    CHECK((q.empty || wm.source_distance().signed_distance(q.w) > 0.5));
  }
  MotionOptions thin;
  thin.shell = 0.1;
  const MotionWarp wt(src, moved, thin);
  CHECK(wt.eval(Vector3d(0, 0, 0.05), false).empty);
  CHECK(wt.eval(Vector3d(0, 0, 0.40), false).empty);
  const MotionWarp::Point nb = wm.eval(Vector3d(0, 0, 1.55), false);
  CHECK_FALSE(nb.empty);
  CHECK((nb.w - Vector3d(0, 0, 0.05)).norm() < 1e-5);
}

TEST_CASE("motion warp: a batch gives the same bytes with 1 and 2 threads") {
  const Mesh src = scene_mesh(32);
  const MotionWarp w(src, bent(src, 30));
  Tensorf pts(3000, 3);
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(-0.8f, 0.8f);
  for (Eigen::Index i = 0; i < pts.rows(); ++i) pts.row(i) << u(rng), u(rng), u(rng);
  WarpedPoints a, b;
  {
    ThreadScope s(1);
    w.apply(pts, true, a);
  }
  {
    ThreadScope s(2);
    w.apply(pts, true, b);
  }
  CHECK(a.points == b.points);
  CHECK(a.jacobian == b.jacobian);
  CHECK(a.empty == b.empty);
  CHECK(a.empty_sdf == b.empty_sdf);
  // And each row is the single-point evaluation.
  const MotionWarp::Point p = w.eval(pts.row(17).transpose().cast<double>(), true);
  CHECK(a.points(17, 0) == float(p.w.x()));
  CHECK(bool(a.empty[17]) == p.empty);
}

TEST_CASE("motion warp: meshes of different topology, NaN vertices and empty meshes are refused by name") {
  const Mesh src = scene_mesh(24);
  auto message = [&](const Mesh& a, const Mesh& b) -> std::string {
    try {
      MotionWarp w(a, b, {}, "source.ply", "posed.ply");
    } catch (const Error& e) {
      return e.what();
    }
    return "";
  };
  Mesh fewer = src;
  fewer.V.conservativeResize(src.V.rows() - 1, 3);
  fewer.F.resize(0, 3);
  Mesh f2 = src;
  f2.F.conservativeResize(src.F.rows() - 1, 3);
  std::string m = message(src, f2);
  CHECK(m.find("posed.ply") != std::string::npos);
  CHECK(m.find(std::to_string(src.F.rows() - 1) + " faces") != std::string::npos);
  Mesh swapped = src;
  std::swap(swapped.F(17, 1), swapped.F(17, 2));
  m = message(src, swapped);
  CHECK(m.find("face 17") != std::string::npos);
  CHECK(m.find("source.ply") != std::string::npos);
  Mesh other = src;
  other.F(5, 0) = other.F(6, 0) == other.F(5, 1) || other.F(6, 0) == other.F(5, 2) ? other.F(7, 0) : other.F(6, 0);
  if (other.F(5, 0) != src.F(5, 0)) CHECK(message(src, other).find("face 5") != std::string::npos);
  Mesh vmore = src;
  vmore.V.conservativeResize(src.V.rows() + 1, 3);
  vmore.V.row(src.V.rows()) << 0, 0, 0;
  m = message(src, vmore);
  CHECK(m.find("vertices") != std::string::npos);
  Mesh nan = src;
  nan.V(3, 1) = std::nanf("");
  m = message(src, nan);
  CHECK(m.find("posed.ply") != std::string::npos);
  CHECK(m.find("vertex 3") != std::string::npos);
  Mesh empty;
  empty.V.resize(0, 3);
  empty.F.resize(0, 3);
  m = message(empty, src);
  CHECK(m.find("source.ply") != std::string::npos);
  CHECK_FALSE(message(src, src).size() > 0);
}

// ---- rendering by bending: a part moved and the whole mesh moved, at 32 x 32 and 48 x 48 ----

namespace {

// The small-preset model trained on the built-in scene when it is there (tests/data/models), otherwise
// the geometric-init sphere (radius 0.5) of the small preset.
struct TestModel {
  NeusModel model;
  bool scene;
};
TestModel test_model() {
  const std::string path = std::string(MNEU_TEST_DATA) + "/models/scene_small.safetensors";
  if (std::filesystem::exists(path)) return {load_model(path), true};
  NeusModel m(ModelConfig::small(), 3);
  // A trained model's density is sharp (inv_s of several hundred); the init's inv_s = e^3 would smear
  // each surface over more than the shell.
  ad::Var<float> v = m.variance();
  v.mutable_value().setConstant(0.6f);  // inv_s = e^6 = 403
  return {std::move(m), false};
}

// The model's zero level set (marching tets on a 64^3 grid over [-0.9, 0.9]^3).
Mesh model_mesh(const NeusModel& m) {
  const RegularGrid g = make_grid(64, Eigen::Vector3f::Constant(-0.9f), Eigen::Vector3f::Constant(0.9f));
  const std::vector<float> v = evaluate_grid_banded(m, g);
  const MarchingTetsResult r = marching_tets(g, v.data());
  Mesh mesh;
  mesh.V = r.V;
  mesh.F = r.F;
  return mesh;
}

// Warped renders place NeuS's own samples (the surface bound is of the unwarped field), so the
// unwarped renders they are compared with do too.
RenderOptions test_render_options() {
  RenderOptions ro;
  ro.n_samples = 32;
  ro.n_importance = 32;
  ro.grid_placement = false;
  return ro;
}

double psnr(const Tensorf& a, const Tensorf& b) {
  const double mse = (a - b).array().square().mean();
  return 10.0 * std::log10(1.0 / std::max(mse, 1e-20));
}

// Möller-Trumbore, both sides: does the ray hit any triangle?
bool ray_hits(const Mesh& m, const Vector3d& o, const Vector3d& d) {
  for (Eigen::Index f = 0; f < m.F.rows(); ++f) {
    const Vector3d a = m.V.row(m.F(f, 0)).transpose().cast<double>(), b = m.V.row(m.F(f, 1)).transpose().cast<double>(),
                   c = m.V.row(m.F(f, 2)).transpose().cast<double>();
    const Vector3d e1 = b - a, e2 = c - a, p = d.cross(e2);
    const double det = e1.dot(p);
    if (std::abs(det) < 1e-18) continue;
    const Vector3d s = o - a;
    const double u = s.dot(p) / det;
    if (u < 0 || u > 1) continue;
    const Vector3d q = s.cross(e1);
    const double v = d.dot(q) / det;
    if (v < 0 || u + v > 1) continue;
    if (e2.dot(q) / det > 0) return true;
  }
  return false;
}

// Distance from the ray o + t d (t >= 0, d unit) to point p.
double ray_point_distance(const Vector3d& o, const Vector3d& d, const Vector3d& p) {
  const double t = std::max(0.0, (p - o).dot(d));
  return (o + t * d - p).norm();
}

}  // namespace

TEST_CASE("bending: a rigid motion of the whole mesh renders like the original seen from inversely moved cameras") {
  const TestModel tm = test_model();
  const Mesh src = model_mesh(tm.model);
  REQUIRE(src.F.rows() > 100);
  const Matrix3d R = Eigen::AngleAxisd(0.5, Vector3d(0.3, -0.2, 1).normalized()).toRotationMatrix();
  const Vector3d t(0.12, -0.05, 0.04);
  const Mesh posed = transformed(src, R, t);
  const MotionWarp warp(src, posed);
  RenderOptions ro = test_render_options();
  RenderOptions rw = ro;
  rw.warp = &warp;
  Eigen::Matrix4d Tinv = Eigen::Matrix4d::Identity();  // posed -> source: x -> R^T (x - t)
  Tinv.block<3, 3>(0, 0) = R.transpose();
  Tinv.block<3, 1>(0, 3) = -R.transpose() * t;
  for (const Camera& cam : orbit_cameras(2, 2.5, 25, 32, 32, 0.9, 15)) {
    const RenderResult bent_r = render_rays(tm.model, camera_rays(cam), rw);
    Camera moved = cam;
    moved.c2w = Tinv * cam.c2w;
    const RenderResult ref = render_rays(tm.model, camera_rays(moved), ro);
    const double p = psnr(bent_r.rgb, ref.rgb);
    MESSAGE("rigid motion PSNR " << p << " dB (" << std::string(tm.scene ? "scene_small" : "geometric-init sphere") << ")");
    CHECK(p >= 35.0);
    CHECK(ref.weight_sum.maxCoeff() > 0.9f);  // the object is in view
  }
}

TEST_CASE("bending: a part moved rigidly leaves far pixels unchanged and matches the posed mesh's silhouette") {
  const TestModel tm = test_model();
  const Mesh src = model_mesh(tm.model);
  // The scene's handle (x > 0.36) or, for the sphere, its cap x > 0.3: rotated about y by 30 degrees,
  // the angle ramping over 0.06 from the attachment.
  const double x0 = tm.scene ? 0.36 : 0.3;
  Mesh posed = src;
  std::vector<Vector3d> moved;  // source and posed positions of every vertex that moves
  for (Eigen::Index i = 0; i < src.V.rows(); ++i) {
    const Vector3d p = src.V.row(i).transpose().cast<double>(), q = bend(p, 30, x0);
    posed.V.row(i) = q.cast<float>().transpose();
    if ((q - p).norm() > 0) moved.push_back(p), moved.push_back(q);
  }
  REQUIRE(moved.size() > 20);
  const MotionWarp warp(src, posed);
  RenderOptions ro = test_render_options();
  RenderOptions rw = ro;
  rw.warp = &warp;
  const double far = 2.0 * warp.shell();
  for (const Camera& cam : orbit_cameras(1, 2.5, 20, 48, 48, 0.9, -90)) {  // the handle side on
    const RayBatch rays = camera_rays(cam);
    const RenderResult before = render_rays(tm.model, rays, ro), after = render_rays(tm.model, rays, rw);
    int n_far = 0, inter = 0, uni = 0;
    float worst_far = 0;
    for (Eigen::Index i = 0; i < rays.rows(); ++i) {
      const Vector3d o = rays.row(i).head<3>().transpose().cast<double>(), d = rays.row(i).tail<3>().transpose().cast<double>();
      double dmin = 1e9;
      for (const Vector3d& p : moved) dmin = std::min(dmin, ray_point_distance(o, d, p));
      if (dmin > far) {
        ++n_far;
        worst_far = std::max(worst_far, (after.rgb.row(i) - before.rgb.row(i)).cwiseAbs().maxCoeff());
      }
      const bool a = after.weight_sum(i, 0) > 0.5f, b = ray_hits(posed, o, d);
      inter += a && b;
      uni += a || b;
    }
    const double iou = double(inter) / std::max(uni, 1);
    MESSAGE("part motion: " << n_far << " far pixels, max colour change " << worst_far << "; silhouette IoU " << iou);
    CHECK(n_far > 500);
    CHECK(worst_far < 0.01f);
    CHECK(iou >= 0.95);
  }
}

}  // namespace test_motion
