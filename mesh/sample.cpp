#include <mneu/mesh/sample.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/core/random.hpp>

namespace mneu {

namespace {

constexpr std::size_t kChunk = 4096;

constexpr std::uint64_t kSampleStage = random_stage("surface samples");

}  // namespace

Tensor<float> sample_surface(const Mesh& m, std::int64_t n, std::uint64_t seed, Tensor<float>* colors_out,
                             Eigen::VectorXi* face_out) {
  validate_mesh(m, "sample_surface");
  if (n < 0) throw Error("sample_surface", "", "negative sample count " + std::to_string(n));
  const Eigen::Index nf = m.F.rows();
  // cdf[f] = area of faces 0..f (double); a zero-area face spans an empty interval and is never drawn.
  std::vector<double> cdf(static_cast<std::size_t>(nf));
  double total = 0;
  for (Eigen::Index f = 0; f < nf; ++f) {
    const Eigen::Vector3d a = m.V.row(m.F(f, 0)).cast<double>().transpose();
    const Eigen::Vector3d b = m.V.row(m.F(f, 1)).cast<double>().transpose();
    const Eigen::Vector3d c = m.V.row(m.F(f, 2)).cast<double>().transpose();
    total += 0.5 * (b - a).cross(c - a).norm();
    cdf[std::size_t(f)] = total;
  }
  if (!(total > 0)) throw Error("sample_surface", "mesh", "total surface area is zero");

  const bool colors = colors_out && m.has_colors();
  Tensor<float> P(n, 3);
  Tensor<float> C(colors ? n : 0, 4);
  Eigen::VectorXi F(face_out ? n : 0);
  parallel_chunks(std::size_t(n), kChunk, [&](std::size_t b, std::size_t e, std::size_t) {
    for (std::size_t i = b; i < e; ++i) {
      Random rng(seed, kSampleStage, 0, i);  // sample i's own stream
      const double t = rng.uniform() * total;
      const double u1 = rng.uniform(), u2 = rng.uniform();
      const auto it = std::upper_bound(cdf.begin(), cdf.end(), t);
      const Eigen::Index f = std::min<Eigen::Index>(Eigen::Index(it - cdf.begin()), nf - 1);
      const double r = std::sqrt(u1);
      const double w0 = 1 - r, w1 = r * (1 - u2), w2 = r * u2;
      const int i0 = m.F(f, 0), i1 = m.F(f, 1), i2 = m.F(f, 2);
      const Eigen::Index row = Eigen::Index(i);
      for (int k = 0; k < 3; ++k)
        P(row, k) = float(w0 * m.V(i0, k) + w1 * m.V(i1, k) + w2 * m.V(i2, k));
      if (colors)
        for (int k = 0; k < 4; ++k) C(row, k) = float(w0 * m.C(i0, k) + w1 * m.C(i1, k) + w2 * m.C(i2, k));
      if (face_out) F(row) = int(f);
    }
  });
  if (colors_out) *colors_out = std::move(C);
  if (face_out) *face_out = std::move(F);
  return P;
}

}  // namespace mneu
