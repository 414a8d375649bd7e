#pragma once
// field/networks.hpp: what NeuS's three networks (sdf_network.hpp, color_network.hpp,
// nerf_background.hpp) share: deterministic parameter init, the positional encoding without a tape,
// weight-normalised weights as plain tensors, and the inference row chunk.
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/tensor.hpp>

namespace mneu {

// Rows per inference task (fixed, so results do not depend on the thread count; DESIGN.md).
constexpr Eigen::Index kInferChunk = 256;

// The random stream of one parameter tensor: mt19937_64 seeded from FNV-1a(name) and the model seed,
// so an initial value depends only on (seed, parameter name), never on threads or on other tensors.
// Uniforms and normals are derived by hand (std::normal_distribution differs between libraries).
class InitRng {
 public:
  InitRng(std::uint64_t seed, const std::string& name);
  double uniform();  // [0, 1), 53 random bits
  double normal();   // N(0, 1), Box-Muller
 private:
  std::mt19937_64 eng_;
};

std::uint64_t fnv1a64(const std::string& s);

// PyTorch's default nn.Linear init: kaiming_uniform_(a = sqrt(5)) gives W ~ U(-1/sqrt(in), 1/sqrt(in));
// the bias has the same bound. W (out x in) and b (1 x out) keep their shapes; names seed the streams.
void torch_linear_init(std::uint64_t seed, const std::string& w_name, Tensorf& W, const std::string& b_name,
                       Tensorf& b);

// Euclidean norm of each row of v (out x in) -> (out x 1): weight norm's g = ||v_row|| at init.
Tensorf row_norms(const Tensorf& v);

// Width of the encoding of d inputs with m frequencies: d (1 + 2m).
inline int encoded_dim(int d, int multires) { return d * (1 + 2 * multires); }

// NeuS's positional encoding without a tape (models/embedder.py): x (N x d) ->
// [x, sin(x), cos(x), sin(2x), cos(2x), ..., sin(2^(m-1) x), cos(2^(m-1) x)] (N x d(1 + 2m)).
// Written into out (rows x encoded_dim) so chunks need no allocation beyond their own.
void positional_encoding_into(const Eigen::Ref<const Tensorf>& x, int multires, Eigen::Ref<Tensorf> out);

// The effective weights of weight-normalised layers, W = g v / ||v_row||, evaluated with the same
// op as the tape (ad::weight_norm) but without recording.
std::vector<Tensorf> weight_norm_values(const std::vector<ad::Var<float>>& g, const std::vector<ad::Var<float>>& v);

// Throws Error(what, "", ...) unless t is rows x cols (rows < 0: any number of rows).
void check_matrix(const Tensorf& t, Eigen::Index rows, Eigen::Index cols, const char* what);

}  // namespace mneu
