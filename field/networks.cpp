// field/networks.cpp: the pieces the NeuS networks share (see networks.hpp).

// GCC 12 reports a false -Wuninitialized inside its own avx512fintrin.h when Eigen's vectorised
// sin/cos is inlined (GCC bug 105593). The warning is located in that header, so the pragma must
// come before the first include.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif
#include <mneu/field/networks.hpp>

#include <cmath>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

std::uint64_t fnv1a64(const std::string& s) {
  std::uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

InitRng::InitRng(std::uint64_t seed, const std::string& name)
    : eng_(fnv1a64(name) ^ (seed * 0x9e3779b97f4a7c15ull + 0x632be59bd9b4e019ull)) {}

double InitRng::uniform() { return double(eng_() >> 11) * 0x1.0p-53; }

double InitRng::normal() {
  // One pair per call, the second value discarded: no hidden state beyond the engine.
  const double u1 = 1.0 - uniform();  // (0, 1]: log is finite
  const double u2 = uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
}

void torch_linear_init(std::uint64_t seed, const std::string& w_name, Tensorf& W, const std::string& b_name,
                       Tensorf& b) {
  const double bound = 1.0 / std::sqrt(double(W.cols()));
  InitRng rw(seed, w_name);
  for (Eigen::Index i = 0; i < W.size(); ++i) W.data()[i] = float((2.0 * rw.uniform() - 1.0) * bound);
  InitRng rb(seed, b_name);
  for (Eigen::Index i = 0; i < b.size(); ++i) b.data()[i] = float((2.0 * rb.uniform() - 1.0) * bound);
}

Tensorf row_norms(const Tensorf& v) {
  Tensorf g(v.rows(), 1);
  for (Eigen::Index r = 0; r < v.rows(); ++r) g(r, 0) = float(v.row(r).cast<double>().norm());
  return g;
}

void positional_encoding_into(const Eigen::Ref<const Tensorf>& x, int multires, Eigen::Ref<Tensorf> out) {
  const Eigen::Index d = x.cols();
  out.leftCols(d) = x;
  for (int i = 0; i < multires; ++i) {
    // Frequencies are powers of two, so f * x is exact: the same arguments as torch's x * freq.
    const float f = std::ldexp(1.f, i);
    const auto fx = (x.array() * f).eval();
    out.middleCols(d + 2 * d * i, d) = fx.sin().matrix();
    out.middleCols(d + 2 * d * i + d, d) = fx.cos().matrix();
  }
}

std::vector<Tensorf> weight_norm_values(const std::vector<ad::Var<float>>& g, const std::vector<ad::Var<float>>& v) {
  ad::NoGrad off;
  std::vector<Tensorf> W;
  W.reserve(v.size());
  for (std::size_t l = 0; l < v.size(); ++l) W.push_back(ad::weight_norm(g[l], v[l]).value());
  return W;
}

std::vector<const Tensorf*> values_of(std::initializer_list<const std::vector<ad::Var<float>>*> groups) {
  std::vector<const Tensorf*> out;
  for (const auto* g : groups)
    for (const auto& v : *g) out.push_back(&v.value());
  return out;
}

void check_matrix(const Tensorf& t, Eigen::Index rows, Eigen::Index cols, const char* what) {
  if ((rows >= 0 && t.rows() != rows) || t.cols() != cols)
    throw Error(what, "", "is " + std::to_string(t.rows()) + " x " + std::to_string(t.cols()) + ", expected " +
                              (rows >= 0 ? std::to_string(rows) : std::string("N")) + " x " + std::to_string(cols));
}

}  // namespace mneu
