// mneu_example: mneu as a library. Makes (or loads) a NeuS model, extracts its mesh by marching
// tetrahedra, writes it as PLY, then runs a few geometry-edit steps towards a moved copy of that mesh
// and prints the Chamfer distance before and after.
//   mneu_example OUT.ply [MODEL]     (MODEL: .safetensors or NeuS .pth; default: a fresh small model)
#include <cstdio>
#include <exception>
#include <string>

#include <mneu/core/error.hpp>
#include <mneu/field/model.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/optim/geometry_edit.hpp>

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: mneu_example OUT.ply [MODEL]\n");
    return 2;
  }
  try {
    mneu::NeusModel model = argc > 2 ? mneu::load_model(argv[2]) : mneu::NeusModel(mneu::ModelConfig::small(), 7);
    // 1. Extraction: SDF on a 48^3 grid over [-1, 1]^3 (NeuS space), marching tetrahedra at 0.
    const mneu::RegularGrid grid = mneu::make_grid(48, Eigen::Vector3f::Constant(-1), Eigen::Vector3f::Constant(1));
    const std::vector<float> sdf = mneu::evaluate_grid(model, grid);
    const mneu::MarchingTetsResult r = mneu::marching_tets(grid, sdf.data(), 0.f);
    mneu::Mesh mesh;
    mesh.V = r.V;
    mesh.F = r.F;
    mneu::write_ply(argv[1], mesh);
    std::printf("extracted %lld vertices, %lld triangles -> %s\n", (long long)mesh.V.rows(), (long long)mesh.F.rows(), argv[1]);
    // 2. Editing: the target is the mesh moved by 0.05 along x; a few steps on a depth-5 octree.
    mneu::Mesh target = mesh;
    target.V.col(0).array() += 0.05f;
    mneu::optim::GeometryEditOptions eo;
    eo.depths = {5};
    eo.iters_per_depth = 3;
    eo.target_samples = 5000;
    eo.eikonal_points = 512;
    const auto rep = mneu::optim::geometry_edit(model, mesh, target, eo);
    std::printf("geometry edit: mean Chamfer %.4e before, %.4e after %d steps\n", rep.chamfer_before, rep.chamfer_after,
                eo.iters_per_depth);
    return rep.chamfer_after <= rep.chamfer_before ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "mneu_example: error: %s\n", e.what());
    return 1;
  }
}
