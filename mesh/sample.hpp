#pragma once
// mesh/sample.hpp: points drawn uniformly by area on a triangle mesh (the S1 samples of the target mesh
// that the Chamfer distance of Sec. 3.4 compares with the extracted vertices).
//
// Each sample picks a face with probability area_f / total area, then a point uniform on that face:
// barycentric (1 - sqrt(u1), sqrt(u1) (1 - u2), sqrt(u1) u2). The random numbers of sample i are its own
// stream Random(seed, "surface samples", 0, i) (core/random.hpp), so the result is the same for a seed
// whatever the number of threads or the chunking.
#include <cstdint>

#include <Eigen/Core>

#include <mneu/core/tensor.hpp>
#include <mneu/mesh/mesh.hpp>

namespace mneu {

// m: a valid mesh with faces and non-zero total area (Error otherwise); n >= 0 samples.
// Returns P n x 3 (float, the units of m.V). colors_out: n x 4 RGBA interpolated barycentrically from the
// vertex colours, or 0 x 4 when m has none. face_out: n face indices, one per sample.
Tensor<float> sample_surface(const Mesh& m, std::int64_t n, std::uint64_t seed, Tensor<float>* colors_out = nullptr,
                             Eigen::VectorXi* face_out = nullptr);

}  // namespace mneu
