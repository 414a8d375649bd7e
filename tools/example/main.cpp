// mneu_example: mneu as a library. Makes (or loads) a NeuS model, extracts its mesh by marching
// tetrahedra, writes it as PLY, then runs a few geometry-edit steps towards a moved copy of that mesh
// and prints the Chamfer distance before and after. First it reads back, here, values the library laid
// out (a model's config, a vector of cameras): built with other compiler flags than mneu (no
// -march=native), a layout that differed between the two would show here.
//   mneu_example OUT.ply [MODEL]     (MODEL: .safetensors or NeuS .pth; default: a fresh small model)
#include <cmath>
#include <cstdio>
#include <exception>
#include <string>

#include <mneu/core/error.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/optim/geometry_edit.hpp>

// Structures built by the library and read here: equal only if both sides agree on their layout.
bool layout_agrees() {
  mneu::ModelConfig cfg = mneu::ModelConfig::small();
  cfg.scale_mat(0, 3) = 0.25;
  cfg.scale_mat(2, 3) = -4.0;
  const mneu::NeusModel m(cfg, 1);  // copied by the library's constructor, read back through config()
  const std::vector<mneu::Camera> cams = mneu::orbit_cameras(3, 2.5, 30.0, 40, 30, 0.9);
  bool ok = m.config().scale_mat(0, 3) == 0.25 && m.config().scale_mat(2, 3) == -4.0 &&
            m.config().sdf.d_hidden == cfg.sdf.d_hidden && cams.size() == 3;
  for (const mneu::Camera& c : cams)
    ok = ok && c.width == 40 && c.height == 30 && std::abs(c.centre().norm() - 2.5) < 1e-9 &&
         (c.c2w.topLeftCorner<3, 3>().transpose() * c.c2w.topLeftCorner<3, 3>() - Eigen::Matrix3d::Identity()).norm() < 1e-9;
  std::printf("layout check (model config, cameras): %s\n", ok ? "agrees" : "DIFFERS");
  return ok;
}

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: mneu_example OUT.ply [MODEL]\n");
    return 2;
  }
  try {
    if (!layout_agrees()) return 1;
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
