#pragma once
// The optim suite's source meshes of a model: marching tetrahedra on a res^3 grid over [-1, 1]^3,
// coloured by colour extraction from `cams` with `ro`.
#include <vector>

#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu::test {

inline Mesh coloured_grid_mesh(const NeusModel& model, int res, const std::vector<Camera>& cams, const RenderOptions& ro) {
  const RegularGrid g = make_grid(res, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const auto values = evaluate_grid(model, g);
  const auto mt = marching_tets(g, values.data(), 0.f);
  Mesh m;
  m.V = mt.V;
  m.F = mt.F;
  m.C = colour_extraction(model, m.V, vertex_normals(m), cams, {.render = ro}).C;
  return m;
}

}  // namespace mneu::test
