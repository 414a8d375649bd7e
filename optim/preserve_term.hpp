#pragma once
// optim/preserve_term.hpp: the geometry edit's preservation term (GeometryEditOptions::preserve_weight).
//
// The colour network reads the SDF network's features, so an SDF update that keeps the unedited surface
// in place can still recolour it. The term holds the SDF network's whole output (sdf and features) at
// anchors, source vertices on the target surface (within 0.1 mean source edge: unchanged) and at least
// preserve_clearance from every changed vertex, each moved along its normal by U(-band, band):
//   mean_points (f - f0)^2 + mean_points,channels (z - z0)^2        (f sdf, z feature; 0: the source model)
// plus, at preserve_points / 4 points uniform in the root cube outside the box of both meshes (grown by
// the clearance), where the target has no surface, mean relu(min(f0, clearance) - f)^2: the field may not
// grow a floater there.
#include <cstdint>
#include <optional>
#include <vector>

#include <Eigen/Geometry>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/random.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu::optim {

struct GeometryEditOptions;

class PreservationTerm {
 public:
  // model: the source model (cloned here); source may be empty (then the term is off).
  PreservationTerm(const NeusModel& model, const Mesh& source, const Mesh& target, const GeometryEditOptions& opt);

  bool enabled() const { return original_.has_value(); }
  std::int64_t anchors() const { return std::int64_t(anchors_.size()); }
  // The term (1 x 1, unweighted) for `model`, its points drawn from rng.
  ad::Var<float> loss(const NeusModel& model, Random& rng) const;

 private:
  Tensorf anchor_points(Random& rng) const;
  Tensorf free_points(Random& rng) const;

  std::vector<Eigen::Index> anchors_;
  Tensorf source_V_, source_normals_;
  std::optional<NeusModel> original_;
  Eigen::AlignedBox3f box_;
  int points_ = 0;
  float band_ = 0, clearance_ = 0, half_ = 1;
};

}  // namespace mneu::optim
