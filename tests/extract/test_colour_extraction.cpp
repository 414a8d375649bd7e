#include <doctest/doctest.h>

#include <mneu/field/camera.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/mesh.hpp>

namespace test_colour_extraction {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

TEST_CASE("a vertex seen by one camera gets the colour of an independent render of its ray") {
  NeusModel model(ModelConfig::small(), 11);
  const Mesh m = grid_surface(model, 24);
  const Tensorf N = vertex_normals(m);
  const Camera cam = look_at({0, 0, 2.5}, {0, 0, 0}, {0, 1, 0}, 64, 64, 0.9);
  RenderOptions ro;
  ro.n_samples = 32;
  ro.n_importance = 32;
  ro.up_sample_steps = 2;
  const ColourExtraction ce = colour_extraction(model, m.V, N, {cam}, {.eps = 0.2f, .render = ro});
  int seen = 0, checked = 0;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector3f p = m.V.row(i).transpose();
    const bool front = N.row(i).z() > 0;  // the camera looks down -z
    if (ce.views[std::size_t(i)] > 0) {
      ++seen;
      CHECK(front);  // the normal test never passes a back-facing vertex
      if (checked < 20) {
        // The ray o -> p rendered on its own.
        const Eigen::Vector3d o = cam.centre(), d = (p.cast<double>() - o).normalized();
        Tensorf ray(1, 6);
        ray << float(o.x()), float(o.y()), float(o.z()), float(d.x()), float(d.y()), float(d.z());
        const RenderResult rr = render_rays(model, ray, ro);
        CHECK(std::abs(rr.rgb(0, 0) - ce.C(i, 0)) < 1e-5f);
        CHECK(std::abs(rr.rgb(0, 2) - ce.C(i, 2)) < 1e-5f);
        CHECK(std::abs(rr.depth(0, 0) - float((p.cast<double>() - o).norm())) <= 0.2f);
        ++checked;
      }
    } else {
      CHECK(ce.C(i, 0) == 0.5f);  // the documented fallback
    }
  }
  CHECK(seen > 0);
  CHECK(seen < m.V.rows());  // the back of the sphere is not seen
}

TEST_CASE("the depth test rejects vertices hidden behind another surface") {
  // Two concentric spheres from a grid SDF are not possible with one network here; instead, a camera
  // placed inside the object sees every vertex from behind its surface: all fail a test.
  NeusModel model(ModelConfig::small(), 11);
  const Mesh m = grid_surface(model, 20);
  const Tensorf N = vertex_normals(m);
  Camera cam = look_at({0, 0, 0.05}, {0, 0, -1}, {0, 1, 0}, 64, 64, 2.5);
  const ColourExtraction ce = colour_extraction(model, m.V, N, {cam});
  for (float v : ce.views) CHECK(v == 0.f);
}

}  // namespace test_colour_extraction
