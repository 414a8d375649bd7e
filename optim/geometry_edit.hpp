#pragma once
// optim/geometry_edit.hpp: propagating a geometry edit of the mesh into the SDF network (paper Sec. 3.4).
//
// Only the SDF network is optimised (colour network, variance and background frozen). For each octree
// depth (coarse to fine, 7, 8, 9 by default) an octree is built from the union of the source and target
// vertices and cut into conforming tets; each iteration evaluates the SDF at its nodes, extracts the
// mesh by marching tets, and minimises
//   L = Chamfer_mean(extracted vertices, target samples) + eikonal_weight * mean((|grad f| - 1)^2)
// (Eikonal at target samples), with Adam (lr 1e-3). dL/dV reaches the network through the node values of
// crossing edges only (mesh/extract.hpp).
#include <cstdint>
#include <functional>
#include <vector>

#include "field/model.hpp"
#include "mesh/mesh.hpp"

namespace mneu::optim {

struct GeometryEditOptions {
  std::vector<int> depths{7, 8, 9};
  int iters_per_depth = 100;
  double lr = 1e-3;
  float eikonal_weight = 1e-4f;
  int octree_k = 8;
  int band = 1;
  std::int64_t target_samples = 100000;  // area-uniform samples of the target mesh
  int eikonal_points = 4096;             // target samples per step for the Eikonal term
  float root_size = 2.f;                 // the octree root cube [-1, 1]^3 (NeuS space)
  std::uint64_t seed = 0;
};

struct GeometryEditProgress {
  int depth = 0;
  long iter = 0, iters = 0;  // over all depths
  float chamfer = 0, eikonal = 0;
  std::int64_t nodes = 0, vertices = 0;
};

struct GeometryEditReport {
  double chamfer_before = 0, chamfer_after = 0;  // mean Chamfer, extraction at the finest depth
  std::vector<std::int64_t> nodes_per_depth;
};

GeometryEditReport geometry_edit(NeusModel& model, const Mesh& source, const Mesh& target,
                                 const GeometryEditOptions& opt,
                                 const std::function<void(const GeometryEditProgress&)>& progress = {});

}  // namespace mneu::optim
