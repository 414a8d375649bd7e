#pragma once
// extract/motion.hpp: mesh-guided object motion. From a source mesh (what `mneu extract` wrote)
// and a posed copy of it with the same vertices and faces (moved in Blender by an armature, a lattice,
// sculpting), a warp W: posed space -> source space with its Jacobian, for rendering the NeuS field in
// the new pose by bending rays (field/warp.hpp, RenderOptions::warp).
//
// Construction (chosen over a tetrahedral cage: no tet mesh to build or keep valid around a posed
// surface that may self-approach, and every piece is a small closed-form least-squares problem):
//  1. Moving least squares, affine. At a query x, the K nearest posed vertices p_i (k-d tree) with their
//     source positions s_i get weights w_i = (1 - |x - p_i|^2 / h^2)^3, h = the distance to the K-th
//     of them (so the K-th weight is 0 and every vertex outside the set has |x - p| >= h: the map is
//     continuous as neighbours enter and leave). The affine map (A, t) minimising
//         sum_i w_i |A p_i + t - s_i|^2 + lambda |A nb - q|^2,   lambda = eps * trace(weighted covariance),
//     is M(x) = A (x - pc) + sc with pc, sc the weighted centroids. nb is the weighted mean of the posed
//     vertex normals and q that of the source normals: the prior decides the direction a flat patch of
//     vertices leaves free (its normal), so that the normal turns with the surface. When the whole pose
//     is affine (the least-squares affine fit A_g of all vertices has residual <= 1e-6 of the size),
//     q = A_g nb instead. Exactness: for a rigid motion (normals rotate: q = R nb) and for an affine one
//     (q = A_g nb) both terms vanish at the true A, so M is exactly that motion everywhere; where the
//     K neighbours did not move, A = I and M(x) = x exactly.
//  2. Shell. sd_p(x) is the signed distance to the posed mesh (closest triangle among those around the
//     nearest vertices; sign by angle-weighted pseudonormals, exact for a closed manifold). With
//     r = shell width and r_in = r/2, beta(x) = 1 where sd_p <= r_in (the whole inside and a band outside)
//     falling by a smoothstep to 0 at sd_p = r; W(x) = x + beta (M(x) - x): identity far from the object.
//     The default r is 6 mean edge lengths of the source mesh; for an affine pose of the whole mesh
//     (where M is exact everywhere) max(that, 4 x the largest vertex displacement): blending a
//     displacement D to zero over r/2 stretches space by up to about 3 D / r, and a strong stretch in
//     the band would tilt the SDF gradient J^T g into fake surfaces (the alpha's cos term). A part
//     moved much further than r in a non-affine pose can show such a band; widen --shell then.
//  3. Ghost. A point at sd_p(x) >= rho (rho = min(2 mean edges, r/4)) outside the posed object must map
//     comparably far from the source surface: where sd_s(W(x)) < sd_p(x) / 2 (inside the source object
//     or near its surface) it is marked empty: that is where the object was before it moved, seen from
//     the identity or from an extrapolated local motion. For a near-isometric pose sd_s(W(x)) ~ sd_p(x),
//     so nothing real is removed. The renderer then uses sd_p(x), the posed mesh's own distance, as the
//     sdf there (positive, >= rho) and no colour.
// Jacobian: analytic (derivatives of the weights, with h moving with x, of the centroids, covariances,
// and of the regulariser; then the blend), tested against central differences of W.
// Assumptions: the source mesh is closed and consistently oriented (it came from marching tetrahedra);
// parts of the object closer than about h move together. Deterministic: every point is computed on its
// own, in double; batches run in fixed chunks.
#include <string>

#include <Eigen/Core>
#include <memory>

#include <mneu/field/warp.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

struct MotionOptions {
  int neighbours = 16;       // K of the MLS fit (>= 4)
  double shell = 0;          // r, in mesh units; 0 = 6 mean edge lengths (affine poses: at least 4 x the displacement)
  double regularise = 0.1;  // eps of lambda (weight of the normal-direction prior)
};

// Same vertex count, same face count, same faces in the same order, and both valid meshes (no NaN/Inf,
// not empty: validate_mesh). Throws Error naming the file and what differs, e.g.
// "posed.ply: face 17: is (3, 4, 8) but (3, 4, 9) in source.ply".
void check_same_topology(const Mesh& source, const Mesh& posed, const std::string& source_name,
                         const std::string& posed_name);

// Signed distance to a closed triangle mesh (negative inside), near-exact: the closest point among the
// triangles around the `candidates` nearest vertices (16 by default); sign from the pseudonormal of the closest feature.
class MeshDistance {
 public:
  explicit MeshDistance(const Mesh& m, int candidates = 16);
  ~MeshDistance();
  MeshDistance(MeshDistance&&) noexcept;
  MeshDistance& operator=(MeshDistance&&) noexcept;
  // grad (if given): d sd / dx = sign * (x - q) / |x - q| (the outward pseudonormal where x is on it).
  double signed_distance(const Eigen::Vector3d& x, Eigen::Vector3d* grad = nullptr) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class MotionWarp final : public PointWarp {
 public:
  // Checks the pair with check_same_topology. Both meshes in the same space (NeuS space for rendering).
  MotionWarp(const Mesh& source, const Mesh& posed, const MotionOptions& opt = {},
             const std::string& source_name = "source", const std::string& posed_name = "posed");
  ~MotionWarp() override;

  struct Point {
    Eigen::Vector3d w;                         // W(x), source space
    Eigen::Matrix3d J = Eigen::Matrix3d::Identity();  // dW/dx (with_jacobian)
    bool empty = false;
    double posed_sd = 0;                       // sd_p(x)
    Eigen::Vector3d posed_grad = Eigen::Vector3d::Zero();
  };
  Point eval(const Eigen::Vector3d& x, bool with_jacobian) const;
  // The MLS map alone (no blend, no ghost test), for tests.
  Eigen::Vector3d mls(const Eigen::Vector3d& x, Eigen::Matrix3d* J = nullptr) const;

  void apply(const Tensorf& points, bool with_jacobian, WarpedPoints& out) const override;

  double shell() const { return shell_; }
  const MeshDistance& posed_distance() const;
  const MeshDistance& source_distance() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  double shell_ = 0;
};

}  // namespace mneu
