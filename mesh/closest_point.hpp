#pragma once
// mesh/closest_point.hpp: closest points on a triangle and on a triangle mesh, exact, in double.
//
// closest_point_on_triangle is Ericson's (Real-Time Collision Detection, 5.1.5): the Voronoi regions of
// the vertices, then of the edges, then the face. Vertex and edge regions give exact zero weights and
// name the feature, which is how callers tell a boundary edge or a vertex from the interior. A degenerate
// (zero-area) triangle gives the closest point of its three edges. Every closest-point query of mneu
// (edit matching, surface metrics, the motion warp's signed distance) goes through it.
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

struct TrianglePoint {
  enum Feature { Interior = 0, EdgeAB = 1, EdgeBC = 2, EdgeCA = 3, VertexA = 4, VertexB = 5, VertexC = 6 };
  double w[3] = {1, 0, 0};  // barycentric weights of the closest point on (a, b, c)
  Feature feature = VertexA;
  Eigen::Vector3d point(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) const {
    return w[0] * a + w[1] * b + w[2] * c;
  }
};

TrianglePoint closest_point_on_triangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                        const Eigen::Vector3d& c);

// The closest point of a query on a triangle mesh.
struct SurfacePoint {
  std::int32_t face = -1;     // the face holding it
  float bary[3] = {0, 0, 0};  // its barycentric weights on m.F.row(face)
  float d2 = 0;               // squared distance query -> point
  bool on_boundary = false;   // it lies on a boundary edge (an edge of exactly one face) or boundary vertex
};

// Closest points on m's triangles (m valid, with faces) of every row of P (#P x 3, finite). Exact
// point-to-triangle distances through an AABB tree, computed in double; parallel over fixed chunks,
// deterministic. Ties keep the first face found in the tree's fixed order.
std::vector<SurfacePoint> closest_surface_points(const Mesh& m, const Tensor<float>& P);

}  // namespace mneu
