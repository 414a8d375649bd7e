#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <random>

#include <mneu/core/parallel.hpp>
#include <mneu/field/scene.hpp>

namespace test_scene {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

// Independent of intersect(): sphere tracing the sdf (exact outside, so steps never cross the surface).
bool sphere_trace(const ProceduralScene& s, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t_hit) {
  double t = 0;
  for (int i = 0; i < 1000000 && t < 10; ++i) {
    const double f = s.sdf(o + t * d);
    if (f < 1e-12) {
      *t_hit = t;
      return true;
    }
    t += f;
  }
  return false;
}

Eigen::Vector3d random_in_ball(std::mt19937_64& rng, double r) {
  std::uniform_real_distribution<double> u(-1, 1);
  for (;;) {
    const Eigen::Vector3d p(u(rng), u(rng), u(rng));
    if (p.squaredNorm() <= 1) return r * p;
  }
}

Eigen::Vector3d random_unit(std::mt19937_64& rng) {
  std::normal_distribution<double> n;
  return Eigen::Vector3d(n(rng), n(rng), n(rng)).normalized();
}

Camera body_camera(int w = 64, int h = 48) {
  // Looks along +y at the body's centre height; the principal ray meets the body at (0, -0.35, 0.05).
  return look_at({0, -2.5, 0.05}, {0, 0, 0.05}, {0, 0, 1}, w, h, 0.9);
}

}  // namespace

TEST_CASE("intersect agrees with sphere tracing of the sdf to 1e-6 over many random rays") {
  const ProceduralScene scene;
  std::mt19937_64 rng(7);
  int hits = 0, misses = 0;
  for (int i = 0; i < 3000; ++i) {
    const Eigen::Vector3d o = 2.0 * random_unit(rng);
    const Eigen::Vector3d d = (random_in_ball(rng, 0.8) - o).normalized();
    double t_exact = 0, t_trace = 0;
    const bool h_exact = scene.intersect(o, d, &t_exact);
    const bool h_trace = sphere_trace(scene, o, d, &t_trace);
    REQUIRE(h_exact == h_trace);
    if (h_exact) {
      ++hits;
      CHECK(std::abs(t_exact - t_trace) < 1e-6);
      CHECK(std::abs(scene.sdf(o + t_exact * d)) < 1e-12);
    } else {
      ++misses;
    }
  }
  CHECK(hits > 1000);
  CHECK(misses > 300);
}

TEST_CASE("intersect from inside the object finds the exit through the union's surface") {
  const ProceduralScene scene;
  std::mt19937_64 rng(11);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d o(0, 0, 0.05);  // body centre, inside
    const Eigen::Vector3d d = random_unit(rng);
    double t = 0;
    REQUIRE(scene.intersect(o, d, &t));
    CHECK(std::abs(scene.sdf(o + t * d)) < 1e-12);
    for (int k = 1; k < 50; ++k) CHECK(scene.sdf(o + (t * k / 50.0) * d) < 0);
    CHECK(scene.sdf(o + (t + 1e-6) * d) > 0);
  }
}

TEST_CASE("sdf is 1-Lipschitz and the exact distance outside the object") {
  const ProceduralScene scene;
  std::mt19937_64 rng(3);
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d a = random_in_ball(rng, 1.2);
    const Eigen::Vector3d b = i % 2 ? random_in_ball(rng, 1.2) : Eigen::Vector3d(a + random_in_ball(rng, 0.02));
    CHECK(std::abs(scene.sdf(a) - scene.sdf(b)) <= (a - b).norm() * (1 + 1e-12) + 1e-15);
  }
  // Exactness outside: the point sdf(p) away along -normal is on the surface (with 1-Lipschitz, no
  // surface point is closer).
  int outside = 0;
  for (int i = 0; i < 5000; ++i) {
    const Eigen::Vector3d p = random_in_ball(rng, 1.0);
    const double s = scene.sdf(p);
    if (s <= 0) continue;
    ++outside;
    CHECK(std::abs(scene.sdf(p - s * scene.normal(p))) < 1e-12);
  }
  CHECK(outside > 3000);
  // A known distance: from (2, 0, 0.05) the nearest surface is the handle's end cap at x = 0.62.
  CHECK(scene.sdf({2, 0, 0.05}) == doctest::Approx(1.38).epsilon(1e-14));
}

TEST_CASE("sdf sign matches inside and outside for points known analytically") {
  const ProceduralScene scene;
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0, 0, 0.05), Eigen::Vector3d(0, 0, 0.39),      // body
                                   Eigen::Vector3d(0.3, 0.3, -0.45), Eigen::Vector3d(-0.31, 0.2, -0.27),  // base
                                   Eigen::Vector3d(0.6, 0, 0.08), Eigen::Vector3d(0.45, 0.0, 0.14),  // handle
                                   Eigen::Vector3d(-0.15, -0.15, 0.49)})                             // knob
    CHECK(scene.sdf(p) < 0);
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(0, 0, 0.45), Eigen::Vector3d(0.5, 0.5, 0),
                                   Eigen::Vector3d(0, 0, -0.55), Eigen::Vector3d(0.65, 0, 0.08),
                                   Eigen::Vector3d(0.45, 0, 0.16), Eigen::Vector3d(0.33, 0.33, -0.4),
                                   Eigen::Vector3d(-0.15, -0.15, 0.51)})
    CHECK(scene.sdf(p) > 0);
  // Body surface point straight above the centre, away from the knob.
  CHECK(std::abs(scene.sdf({0, 0, 0.40})) < 1e-15);
}

TEST_CASE("everything lies inside radius 0.8") {
  const ProceduralScene scene;
  CHECK(scene.bounding_radius() <= 0.75);
  std::mt19937_64 rng(5);
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector3d p = random_unit(rng) * (0.8 + 0.4 * (i / 20000.0));
    CHECK(scene.sdf(p) > 0);
  }
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Vector3d o = 3.0 * random_unit(rng), d = (random_in_ball(rng, 0.8) - o).normalized();
    double t;
    if (scene.intersect(o, d, &t)) CHECK((o + t * d).norm() < 0.8);
  }
}

TEST_CASE("colour is albedo in [0.1, 0.9] with several distinct colours on the surface") {
  const ProceduralScene scene;
  std::mt19937_64 rng(9);
  double lo = 1, hi = 0;
  int reddish = 0, bluish = 0;
  for (int i = 0; i < 2000; ++i) {
    const Eigen::Vector3d o = 3.0 * random_unit(rng), d = (random_in_ball(rng, 0.5) - o).normalized();
    double t;
    if (!scene.intersect(o, d, &t)) continue;
    const Eigen::Vector3d c = scene.color(o + t * d);
    lo = std::min(lo, c.minCoeff());
    hi = std::max(hi, c.maxCoeff());
    reddish += c.x() > c.z() + 0.3;
    bluish += c.z() > c.x() + 0.2;
  }
  CHECK(lo >= 0.1);
  CHECK(hi <= 0.9);
  CHECK(reddish > 100);
  CHECK(bluish > 100);
}

TEST_CASE("a pixel known to hit the body has the albedo of the hit point") {
  const ProceduralScene scene;
  const Camera cam = body_camera();
  const Eigen::Vector3d hit(0, -0.35, 0.05);
  Image8 mask;
  const Image8 img = render_scene(scene, cam, true, &mask);
  const Eigen::Vector3d c = scene.color(hit);
  for (int k = 0; k < 3; ++k) CHECK(int(img.at(32, 24, k)) == int(std::lround(255 * c[k])));
  CHECK(img.at(32, 24, 3) == 255);
  CHECK(mask.at(32, 24, 0) == 255);

  const SceneRender f = render_scene_float(scene, cam, true);
  const std::size_t i = 24 * 64 + 32;
  for (int k = 0; k < 3; ++k) CHECK(f.rgb.data[i * 3 + k] == doctest::Approx(c[k]).epsilon(1e-6));
  CHECK(f.depth.data[i] == doctest::Approx(2.15).epsilon(1e-7));
  CHECK(f.mask.data[i] == 1.0f);
  CHECK(f.normal.data[i * 3 + 1] == doctest::Approx(-1).epsilon(1e-7));
}

TEST_CASE("background pixels have alpha 0 and the background colour") {
  const ProceduralScene scene;
  const Camera cam = body_camera();
  for (bool white : {true, false}) {
    Image8 mask;
    const Image8 img = render_scene(scene, cam, white, &mask);
    const SceneRender f = render_scene_float(scene, cam, white);
    int background = 0;
    for (int y = 0; y < cam.height; ++y)
      for (int x = 0; x < cam.width; ++x) {
        const std::size_t i = std::size_t(y) * cam.width + x;
        CHECK(img.at(x, y, 3) == mask.at(x, y, 0));
        CHECK((f.mask.data[i] == 1.0f) == (mask.at(x, y, 0) == 255));
        if (mask.at(x, y, 0) != 0) continue;
        ++background;
        for (int k = 0; k < 3; ++k) {
          CHECK(img.at(x, y, k) == (white ? 255 : 0));
          CHECK(f.rgb.data[i * 3 + k] == (white ? 1.0f : 0.0f));
        }
        CHECK(f.depth.data[i] == 0.0f);
      }
    CHECK(img.at(0, 0, 3) == 0);
    CHECK(background > cam.width * cam.height / 3);
    CHECK(background < cam.width * cam.height * 9 / 10);
  }
}

TEST_CASE("renders are byte-identical with 1 and 2 threads") {
  const ProceduralScene scene;
  const Camera cam = look_at({1.6, -1.7, 0.9}, {0, 0, 0}, {0, 0, 1}, 97, 71, 0.9);
  Image8 a, b, ma, mb;
  SceneRender fa, fb;
  {
    ThreadScope s(1);
    a = render_scene(scene, cam, false, &ma);
    fa = render_scene_float(scene, cam, false);
  }
  {
    ThreadScope s(2);
    b = render_scene(scene, cam, false, &mb);
    fb = render_scene_float(scene, cam, false);
  }
  CHECK(a.data == b.data);
  CHECK(ma.data == mb.data);
  auto same = [](const ImageF& x, const ImageF& y) {
    return x.data.size() == y.data.size() && std::memcmp(x.data.data(), y.data.data(), x.data.size() * 4) == 0;
  };
  CHECK(same(fa.rgb, fb.rgb));
  CHECK(same(fa.depth, fb.depth));
  CHECK(same(fa.normal, fb.normal));
}

}  // namespace test_scene
