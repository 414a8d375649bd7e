// extract/raster: coverage, depth order and colour interpolation against hand-computed projections.
#include <doctest/doctest.h>

#include <cmath>

#include <mneu/field/camera.hpp>
#include <mneu/extract/raster.hpp>

namespace test_raster {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {
// A camera at (0,0,-3) looking along +z (OpenCV: +y down), 41 x 41 pixels, fx = fy = 20, cx = cy = 20.
Camera front_camera() {
  Camera c;
  c.width = c.height = 41;
  c.fx = c.fy = 20;
  c.cx = c.cy = 20;
  c.c2w.block<3, 1>(0, 3) = Eigen::Vector3d(0, 0, -3);
  return c;
}
Mesh quad(float z, float half, Eigen::Vector4f rgba) {
  Mesh m;
  m.V.resize(4, 3);
  m.V << -half, -half, z, half, -half, z, half, half, z, -half, half, z;
  m.F.resize(2, 3);
  m.F << 0, 1, 2, 0, 2, 3;
  m.C.resize(4, 4);
  for (int i = 0; i < 4; ++i) m.C.row(i) = rgba.transpose();
  return m;
}
}  // namespace

TEST_CASE("raster: a quad covers exactly the pixels its projection contains") {
  const Camera cam = front_camera();
  // Quad at z = 0 (depth 3), half size 0.6: projects to |x - 20| <= 20 * 0.6 / 3 = 4 pixels.
  std::vector<std::uint8_t> cov;
  RasterOptions ro;
  ro.shade = false;
  const Image8 im = rasterize_mesh(quad(0.f, 0.6f, {1, 0, 0, 1}), cam, ro, &cov);
  int covered = 0;
  for (int y = 0; y < 41; ++y)
    for (int x = 0; x < 41; ++x) {
      const bool inside = std::abs(x - 20) <= 4 && std::abs(y - 20) <= 4;
      const bool strict = std::abs(x - 20) < 4 && std::abs(y - 20) < 4;
      const bool c = cov[std::size_t(y) * 41 + x];
      covered += c;
      if (strict) CHECK(c);
      if (!inside) CHECK_FALSE(c);
      if (c) {
        CHECK(im.at(x, y, 0) == 255);
        CHECK(im.at(x, y, 1) == 0);
      }
    }
  CHECK(covered >= 49);  // the 7x7 strict interior at least
  CHECK(covered <= 81);  // the 9x9 closed square at most
}

TEST_CASE("raster: the nearer surface wins regardless of face order") {
  const Camera cam = front_camera();
  Mesh a = quad(0.5f, 0.6f, {0, 0, 1, 1}), b = quad(-0.5f, 0.3f, {0, 1, 0, 1});  // b nearer, smaller
  for (int order = 0; order < 2; ++order) {
    const Mesh& first = order ? b : a;
    const Mesh& second = order ? a : b;
    Mesh m;
    m.V.resize(8, 3);
    m.V << first.V, second.V;
    m.C.resize(8, 4);
    m.C << first.C, second.C;
    m.F.resize(4, 3);
    m.F << first.F, (second.F.array() + 4).matrix();
    RasterOptions ro;
    ro.shade = false;
    const Image8 im = rasterize_mesh(m, cam, ro);
    // centre: b (green, at depth 2.5) hides a (blue, depth 3.5)
    CHECK(im.at(20, 20, 1) == 255);
    CHECK(im.at(20, 20, 2) == 0);
    // b projects to |x - 20| <= 20 * 0.3 / 2.5 = 2.4; a to 20 * 0.6 / 3.5 = 3.43: pixel 23 sees only a
    CHECK(im.at(23, 20, 2) == 255);
    CHECK(im.at(23, 20, 1) == 0);
  }
}

TEST_CASE("raster: colours interpolate perspective-correctly along a tilted edge") {
  Camera cam = front_camera();
  // A triangle in the plane x = 0.4 z ... simpler: a quad tilted in depth, colour 0 at the near edge
  // (z = -1) and 1 at the far edge (z = 1). At the image centre the ray hits z = 0, which is halfway in
  // world space, so the perspective-correct colour is 0.5 (affine screen interpolation would not give it).
  Mesh m;
  m.V.resize(4, 3);
  m.V << -1, -1, -1, 1, -1, -1, 1, 1, 1, -1, 1, 1;  // y from -1 (near) to 1 (far)
  m.F.resize(2, 3);
  m.F << 0, 1, 2, 0, 2, 3;
  m.C.resize(4, 4);
  m.C << 0, 0, 0, 1, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1;
  RasterOptions ro;
  ro.shade = false;
  const Image8 im = rasterize_mesh(m, cam, ro);
  CHECK(std::abs(int(im.at(20, 20, 0)) - 128) <= 1);
}

TEST_CASE("raster: bad meshes are rejected, empty meshes give the background") {
  const Camera cam = front_camera();
  Mesh bad = quad(0, 0.5f, {1, 1, 1, 1});
  bad.F(0, 2) = 7;
  CHECK_THROWS(rasterize_mesh(bad, cam));
  RasterOptions ro;
  ro.background = {0.2f, 0.4f, 0.6f};
  const Image8 im = rasterize_mesh(Mesh{}, cam, ro);
  CHECK(im.at(3, 5, 0) == 51);
  CHECK(im.at(3, 5, 2) == 153);
}

}  // namespace test_raster
