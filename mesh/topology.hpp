#pragma once
// mesh/topology.hpp: combinatorial checks and connected components of triangle meshes.
//
// V #V x 3 positions, F #F x 3 vertex indices (the type of mesh.hpp's FaceMat, so Mesh::F passes as is).
// Indices must lie in [0, #V); a face outside that range throws Error("topology", "face j", ...).
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>

namespace mneu {

struct TopologyReport {
  bool watertight = false;             // every undirected edge is in exactly 2 faces (and there are faces)
  bool consistently_oriented = false;  // no directed edge is used by two faces
  int64_t duplicate_vertices = 0;      // vertices whose x, y, z equal (==) those of a lower-index vertex
  int64_t zero_area_faces = 0;         // faces with a repeated index or |(v1-v0) x (v2-v0)| == 0 in double
  int64_t unreferenced_vertices = 0;   // vertices no face uses (they count in euler)
  int64_t boundary_edges = 0;          // undirected edges in exactly 1 face
  int64_t nonmanifold_edges = 0;       // undirected edges in 3 or more faces
  int64_t euler = 0;                   // V - E + F with V = #V, E = number of distinct undirected edges
  int64_t components = 0;              // face_components count (faces joined through shared vertices)
};

TopologyReport topology_report(const Tensor<float>& V,
                               const Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor>& F);

// Labels faces by connected component, two faces being connected when they share a vertex. Returns #F
// labels in [0, count); components are numbered in the order of their first face. count may be null.
std::vector<int32_t> face_components(const Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor>& F,
                                     int32_t* count = nullptr);

// Signed volume enclosed by a closed, consistently oriented mesh (sum of v0 . (v1 x v2) / 6, in double):
// positive when the faces are counter-clockwise seen from outside.
double signed_volume(const Tensor<float>& V,
                     const Eigen::Matrix<int32_t, Eigen::Dynamic, 3, Eigen::RowMajor>& F);

}  // namespace mneu
