#include <mneu/optim/geometry_edit.hpp>

#include <tuple>

#include <mneu/optim/geometry_editor.hpp>

namespace mneu::optim {

// Sec. 3.4: for each octree depth, coarse to fine, iterate {extract the mesh of the field on the octree
// grid, compare it with the target (Chamfer), update the SDF network}; a step that diverges is undone
// by the editor's step control and done again with a smaller step.
GeometryEditReport geometry_edit(NeusModel& model, const Mesh& source, const Mesh& target,
                                 const GeometryEditOptions& opt,
                                 const std::function<void(const GeometryEditProgress&)>& progress) {
  GeometryEditor editor(model, source, target, opt);
  double before = 0, vertex_before = 0;
  std::tie(before, vertex_before) = editor.measure();
  const long total = long(opt.depths.size()) * opt.iters_per_depth;
  for (int depth : opt.depths) {
    editor.set_depth(depth);
    while (editor.depth_step() < opt.iters_per_depth) {
      const GeometryStep s = editor.step();
      if (progress)
        progress({depth, s.iter + 1, total, s.chamfer, s.eikonal, s.preserve, s.nodes, s.evaluated, s.mesh.V.rows(), s.event});
    }
  }
  editor.check_parameters();
  GeometryEditReport rep = editor.report();
  rep.chamfer_before = before;
  rep.vertex_chamfer_before = vertex_before;
  std::tie(rep.chamfer_after, rep.vertex_chamfer_after) = editor.measure();
  return rep;
}

}  // namespace mneu::optim
