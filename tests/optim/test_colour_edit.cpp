#include <doctest/doctest.h>

#include "field/camera.hpp"
#include "mesh/colour_extraction.hpp"
#include "mesh/extract.hpp"
#include "optim/colour_edit.hpp"

using namespace mneu;

TEST_CASE("a colour edit paints the field where the mesh was painted and only the colour network moves") {
  NeusModel model(ModelConfig::small(), 2);
  const Tensorf sdf_before = model.params().at("sdf.lin0.weight_v").value();
  const RegularGrid g = make_grid(32, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const auto values = evaluate_grid(model, g);
  const auto r = marching_tets(g, values.data(), 0.f);
  Mesh m;
  m.V = r.V;
  m.F = r.F;
  RenderOptions ro;
  ro.n_samples = 16;
  ro.n_importance = 16;
  ro.up_sample_steps = 2;
  const auto cams = sphere_cameras(12, 2.5, 64, 64, 0.9);
  m.C = colour_extraction(model, m.V, vertex_normals(m), cams, {.render = ro}).C;
  // Paint a cap red.
  std::vector<std::uint8_t> painted(std::size_t(m.V.rows()), 0);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (m.V(i, 2) > 0.25f) {
      painted[std::size_t(i)] = 1;
      m.C.row(i).head<3>() << 0.9f, 0.1f, 0.1f;
    }
  optim::ColourEditOptions o;
  o.iters = 120;
  o.batch = 256;
  o.lr = 5e-3;
  o.render = ro;
  o.aug_cameras = 10;
  const auto rep = optim::colour_edit(model, m, painted, cams, o);
  MESSAGE("painted error " << rep.painted_error_before << " -> " << rep.painted_error_after << ", unpainted "
                           << rep.unpainted_error_before << " -> " << rep.unpainted_error_after);
  CHECK(rep.painted_pairs > 0);
  CHECK(rep.painted_error_after < 0.5 * rep.painted_error_before);  // measured: 0.418 -> 0.072
  CHECK(rep.unpainted_error_after < 0.05);                           // measured: 0.010 -> 0.015
  CHECK((model.params().at("sdf.lin0.weight_v").value().array() == sdf_before.array()).all());
}

TEST_CASE("a colour edit of a mesh without colours is a clear error") {
  NeusModel model(ModelConfig::small(), 2);
  Mesh m;
  m.V = Tensorf::Random(3, 3);
  m.F.resize(1, 3);
  m.F << 0, 1, 2;
  CHECK_THROWS_WITH(optim::colour_edit(model, m, {0, 0, 0}, sphere_cameras(2, 2.5, 8, 8, 0.9), {}),
                    doctest::Contains("no vertex colours"));
}
