#include <mneu/optim/preserve_term.hpp>

#include <algorithm>
#include <cmath>

#include <mneu/autodiff/ops.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/kdtree.hpp>
#include <mneu/optim/geometry_edit.hpp>

namespace mneu::optim {

using Eigen::Index;

namespace {

// The changed points: source vertices off the target surface, target vertices off the source surface.
Tensorf changed_points(const Mesh& source, const Mesh& target, const std::vector<SurfacePoint>& cp, double tol2) {
  const auto tp = closest_surface_points(source, target.V);  // target vertex -> source surface
  std::vector<Eigen::Vector3f> changed;
  for (Index i = 0; i < source.V.rows(); ++i)
    if (double(cp[std::size_t(i)].d2) > tol2) changed.push_back(source.V.row(i).transpose());
  for (Index i = 0; i < target.V.rows(); ++i)
    if (double(tp[std::size_t(i)].d2) > tol2) changed.push_back(target.V.row(i).transpose());
  Tensorf C(Index(changed.size()), 3);
  for (std::size_t i = 0; i < changed.size(); ++i) C.row(Index(i)) = changed[i].transpose();
  return C;
}

}  // namespace

PreservationTerm::PreservationTerm(const NeusModel& model, const Mesh& source, const Mesh& target,
                                   const GeometryEditOptions& opt)
    : points_(opt.preserve_points), band_(opt.preserve_band), clearance_(opt.preserve_clearance),
      half_(opt.root_size / 2) {
  // Free space: the box around both meshes, grown by the clearance.
  for (const Mesh* m : {&source, &target})
    for (Index i = 0; i < m->V.rows(); ++i) box_.extend(Eigen::Vector3f(m->V.row(i).transpose()));
  box_.min().array() -= clearance_;
  box_.max().array() += clearance_;
  if (!(opt.preserve_weight > 0 && opt.preserve_points > 0) || source.V.rows() == 0) return;
  const double tol = 0.1 * mean_edge_length(source), tol2 = tol * tol;
  const auto cp = closest_surface_points(target, source.V);  // source vertex -> target surface
  const Tensorf changed = changed_points(source, target, cp, tol2);
  std::vector<Index> near_idx;
  std::vector<float> near_d2(std::size_t(source.V.rows()), INFINITY);
  if (changed.rows() > 0) KdTree<float>(changed, "changed points").nearest(source.V, near_idx, near_d2);
  const float clear2 = clearance_ * clearance_;
  for (Index i = 0; i < source.V.rows(); ++i)
    if (double(cp[std::size_t(i)].d2) <= tol2 && near_d2[std::size_t(i)] >= clear2) anchors_.push_back(i);
  source_V_ = source.V;
  source_normals_ = vertex_normals(source);
  original_.emplace(model.clone());
}

Tensorf PreservationTerm::anchor_points(Random& rng) const {
  Tensorf A(anchors_.empty() ? 0 : points_, 3);
  for (Index i = 0; i < A.rows(); ++i) {
    const Index v = anchors_[std::size_t(rng.below(anchors_.size()))];
    const float t = float(rng.uniform(-band_, band_));
    A.row(i) = source_V_.row(v) + t * source_normals_.row(v);
  }
  return A;
}

// Uniform in the root cube, outside the box (at most 8 tries each).
Tensorf PreservationTerm::free_points(Random& rng) const {
  const int n_free = std::max(1, points_ / 4);
  std::vector<Eigen::Vector3f> fp;
  for (int i = 0; i < n_free; ++i)
    for (int t = 0; t < 8; ++t) {
      Eigen::Vector3f x;
      for (int c = 0; c < 3; ++c) x[c] = float(rng.uniform(-half_, half_));
      if (!box_.contains(x)) {
        fp.push_back(x);
        break;
      }
    }
  Tensorf F(Index(fp.size()), 3);
  for (std::size_t i = 0; i < fp.size(); ++i) F.row(Index(i)) = fp[i].transpose();
  return F;
}

ad::Var<float> PreservationTerm::loss(const NeusModel& model, Random& rng) const {
  using namespace ad;
  const Tensorf A = anchor_points(rng), F = free_points(rng);
  Var<float> lp = constant(Tensorf(Tensorf::Zero(1, 1)));
  if (A.rows() > 0) {
    SdfOutput ref;
    {
      NoGrad off;
      ref = original_->sdf_forward(constant(A), false);
    }
    const SdfOutput cur = model.sdf_forward(constant(A), false);
    lp = add(mean(square(sub(cur.sdf, constant(ref.sdf.value())))),
             mean(square(sub(cur.feature, constant(ref.feature.value())))));
  }
  if (F.rows() > 0) {
    // Hinge: the sdf may not fall below min(f0, clearance) there (may rise: free to clear).
    Tensorf floor_v;
    {
      NoGrad off;
      floor_v = original_->sdf_forward(constant(F), false, false).sdf.value().cwiseMin(clearance_);
    }
    const SdfOutput cur = model.sdf_forward(constant(F), false, false);  // the sdf alone
    lp = add(lp, mean(square(relu(sub(constant(floor_v), cur.sdf)))));
  }
  return lp;
}

}  // namespace mneu::optim
