#include <doctest/doctest.h>

#include "mesh/grid.hpp"
#include "mesh/marching_tets.hpp"
#include "optim/geometry_edit.hpp"

using namespace mneu;

namespace {
// A sphere mesh of radius r, centre c, from an analytic SDF on a grid.
Mesh sphere(float r, Eigen::Vector3f c, int n = 40) {
  const RegularGrid g = make_grid(n, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  std::vector<float> v(static_cast<std::size_t>(g.num_nodes()));
  for (std::int64_t i = 0; i < g.num_nodes(); ++i) v[std::size_t(i)] = (g.node(i) - c).norm() - r;
  const auto mt = marching_tets(g, v.data(), 0.f);
  Mesh m;
  m.V = mt.V;
  m.F = mt.F;
  return m;
}
}  // namespace

TEST_CASE("a geometry edit moves the field's surface to the target mesh (Chamfer cut at least 5x)") {
  NeusModel model(ModelConfig::small(), 1);
  const Tensorf color_before = model.params().at("color.lin0.weight_v").value();
  // Source: the geometric-init surface (about a sphere of radius 0.5); target: a shifted, larger sphere.
  const Mesh source = sphere(0.45f, Eigen::Vector3f::Zero());
  const Mesh target = sphere(0.55f, Eigen::Vector3f(0.1f, 0.f, 0.f));
  optim::GeometryEditOptions o;
  o.depths = {5, 6};
  o.iters_per_depth = 40;
  o.lr = 3e-3;
  o.target_samples = 20000;
  o.eikonal_points = 1024;
  const auto rep = optim::geometry_edit(model, source, target, o);
  MESSAGE("mean Chamfer before " << rep.chamfer_before << " after " << rep.chamfer_after);
  CHECK(rep.chamfer_after * 5 < rep.chamfer_before);  // measured: 79x
  // The colour network is frozen.
  CHECK((model.params().at("color.lin0.weight_v").value().array() == color_before.array()).all());
}

TEST_CASE("a target outside the editable box is an error and the model is untouched") {
  NeusModel model(ModelConfig::small(), 1);
  const Tensorf before = model.params().at("sdf.lin0.weight_v").value();
  Mesh target = sphere(0.3f, Eigen::Vector3f::Zero());
  target.V.col(0).array() += 5.f;
  CHECK_THROWS_WITH(optim::geometry_edit(model, sphere(0.4f, Eigen::Vector3f::Zero()), target, {}),
                    doctest::Contains("outside the editable box"));
  CHECK((model.params().at("sdf.lin0.weight_v").value().array() == before.array()).all());
}
