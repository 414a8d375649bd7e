#pragma once
// field/ray_samples.hpp: the renderer's sample geometry along rays (render.cpp), shared with the
// frozen-density cache (field/frozen_density.cpp) so that both place and weight samples identically.
// rays: R x 6 (origin, direction); z: R x S distances along each ray (units of |d|).
#include <vector>

#include <mneu/core/tensor.hpp>

namespace mneu::ray {

// Throws mneu::Error unless rays is N x 6 with finite values and non-zero directions (near/far divide
// by d.d: a zero direction would make every output NaN).
void check(const Tensorf& rays);

// R*S x 3 points o + z d, ray-major.
Tensorf points_at(const Tensorf& rays, const Tensorf& z);
// Distances between samples (the last gets sample_dist) and mid-interval distances, both R x S.
void dists_and_mids(const Tensorf& z, float sample_dist, Tensorf& dist, Tensorf& mid);
// The rays of the given rows, in that order (rays itself when rows are 0..R-1).
Tensorf rows_of(const Tensorf& rays, const std::vector<Eigen::Index>& rows);
// R*S x 3: each ray's direction repeated S times.
Tensorf repeat_dirs(const Tensorf& rays, Eigen::Index S);
// z_vals_feed of renderer.py: inner distances z and background distances z_out merged and sorted
// (stable: inner first on ties).
Tensorf background_feed(const Tensorf& z, const Tensorf& z_out);

}  // namespace mneu::ray
