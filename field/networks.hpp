#pragma once
// field/networks.hpp: what NeuS's three networks (sdf_network.hpp, color_network.hpp,
// nerf_background.hpp) share: deterministic parameter init, the positional encoding without a tape,
// weight-normalised weights as plain tensors, and the inference row chunk.
#include <cstdint>
#include <cstring>
#include <memory>
#include <mutex>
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

// What a network prepares from its parameters for inference (weights normalised and packed for the
// kernel), kept while the parameters' values stay what it was built from. Every get() compares them in
// full with a copy taken at build time: a few MB of reads, a small part of preparing again, and an
// optimiser step, a load or any other change of a value is seen whatever made it. Thread-safe (calls
// from parallel chunks share one build). A copied or moved-to owner starts empty.
template <class T>
class PreparedCache {
 public:
  PreparedCache() = default;
  PreparedCache(const PreparedCache&) {}
  PreparedCache(PreparedCache&&) noexcept {}
  PreparedCache& operator=(const PreparedCache&) { clear(); return *this; }
  PreparedCache& operator=(PreparedCache&&) noexcept { clear(); return *this; }

  template <class Build>
  std::shared_ptr<const T> get(const std::vector<const Tensorf*>& params, Build&& build) const {
    std::shared_ptr<const Entry> e;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      e = entry_;
    }
    if (!e || !same(e->params, params)) {
      std::vector<Tensorf> copy;
      copy.reserve(params.size());
      for (const Tensorf* p : params) copy.push_back(*p);
      e = std::make_shared<const Entry>(Entry{std::move(copy), build()});
      std::lock_guard<std::mutex> lock(mutex_);
      entry_ = e;
    }
    return std::shared_ptr<const T>(e, &e->value);
  }

 private:
  struct Entry {
    std::vector<Tensorf> params;
    T value;
  };
  static bool same(const std::vector<Tensorf>& a, const std::vector<const Tensorf*>& b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i)
      if (a[i].rows() != b[i]->rows() || a[i].cols() != b[i]->cols() ||
          std::memcmp(a[i].data(), b[i]->data(), sizeof(float) * std::size_t(a[i].size())) != 0)
        return false;
    return true;
  }
  void clear() {
    std::lock_guard<std::mutex> lock(mutex_);
    entry_.reset();
  }
  mutable std::mutex mutex_;
  mutable std::shared_ptr<const Entry> entry_;
};

// The values of parameters, for PreparedCache::get.
std::vector<const Tensorf*> values_of(std::initializer_list<const std::vector<ad::Var<float>>*> groups);

// Throws Error(what, "", ...) unless t is rows x cols (rows < 0: any number of rows).
void check_matrix(const Tensorf& t, Eigen::Index rows, Eigen::Index cols, const char* what);

}  // namespace mneu
