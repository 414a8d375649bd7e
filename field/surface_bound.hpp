#pragma once
// field/surface_bound.hpp: where a model's surface can be, for the accelerated sampler
// (DESIGN.md "Sampling only where a NeuS surface can be").
//
// A regular grid of the SDF network's values f_v and gradient norms |grad f|_v over [-extent, extent]^3.
// Each cell gets a Lipschitz bound L_c = margin * (the largest gradient norm over the nodes of the cell
// and of its 26 neighbours) + floor, and then for a point p in that cell, from each corner v,
//     f_v - L_c |p - v|  <=  f(p)  <=  f_v + L_c |p - v|,
// of which bounds() returns the tightest over the 8 corners. L_c is measured, not proven: a network
// whose gradient peaks between nodes by more than the margin allows breaks the bound. The margin (1.5)
// and the floor (0.1) are what the accuracy checks of tests/field/test_sampler.cpp and `mneu bench
// render` were measured with.
//
// Building it evaluates the SDF and its gradient at resolution^3 nodes (64^3 = 262 k: about 3 s on the
// reference network, 2 threads). A model keeps the bound of its current SDF parameters (cached_bound):
// the accelerated paths of one model share it until a parameter changes.
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>

namespace mneu {

class NeusModel;

struct SurfaceBoundOptions {
  int resolution = 64;     // nodes per axis
  float extent = 1.5f;     // the grid covers [-extent, extent]^3 in NeuS space
  float margin = 1.5f;     // on the measured gradient norm
  float floor = 0.1f;      // added to every cell's Lipschitz bound
};

class SurfaceBound {
 public:
  SurfaceBound(const NeusModel& model, const SurfaceBoundOptions& opt = {});

  // Bounds on the SDF at p and the Lipschitz bound of p's cell; false (lo = -inf, hi = +inf, L = +inf)
  // outside the grid.
  bool bounds(const Eigen::Vector3f& p, float* lo, float* hi, float* lipschitz) const;
  // The grid's trilinear interpolation of the SDF at p (NaN outside the grid).
  float interpolate(const Eigen::Vector3f& p) const;
  // The Lipschitz bound of p's cell (+inf outside the grid).
  float lipschitz(const Eigen::Vector3f& p) const;

  const SurfaceBoundOptions& options() const { return opt_; }
  std::int64_t nodes() const { return std::int64_t(values_.size()); }
  double build_seconds() const { return seconds_; }

 private:
  bool cell_of(const Eigen::Vector3f& p, int c[3]) const;
  std::size_t node(int i, int j, int k) const { return (std::size_t(i) * std::size_t(n_) + std::size_t(j)) * std::size_t(n_) + std::size_t(k); }

  SurfaceBoundOptions opt_;
  int n_ = 0;        // nodes per axis
  float h_ = 0;      // node spacing
  std::vector<float> values_;     // n^3, x-major
  std::vector<float> cell_lip_;   // (n-1)^3
  double seconds_ = 0;
};

// A model's cache slot (NeusModel::bound_cache): the last bound built and what it was built from.
struct SurfaceBoundCache {
  std::mutex mutex;
  std::uint64_t hash = 0;
  SurfaceBoundOptions options;
  std::shared_ptr<const SurfaceBound> bound;
};

// The model's bound for its current SDF parameters: built on first use, rebuilt when the SDF network's
// parameters changed since (a 64-bit hash of their values) or the options differ; thread-safe.
std::shared_ptr<const SurfaceBound> cached_bound(const NeusModel& model, const SurfaceBoundOptions& opt = {});

}  // namespace mneu
