// autodiff/kernel.cpp: packing and the register-blocked micro-kernel (kernel.hpp).
#include <mneu/autodiff/kernel.hpp>

#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <utility>
#include <vector>

#if defined(__AVX512F__) || (defined(__AVX2__) && defined(__FMA__))
#include <immintrin.h>
#endif

#include <mneu/core/error.hpp>

namespace mneu::ad {

using Eigen::Index;

namespace {

// ---- vectors of the build's width: load, partial load/store, broadcast, fused multiply-add ----------
// MR x NV vectors of C stay in registers: AVX-512 has 32 (6 x 4 = 24 accumulators: a 256-wide layer is
// four full panels), AVX2 16 (6 x 2), the portable form is sized for 16 (4 x 2). A panel narrower than NV
// vectors takes more rows instead, up to 8 (more rows than that run out of address registers).

template <class S>
struct Simd;

#if defined(__AVX512F__)
template <>
struct Simd<float> {
  using V = __m512;
  static constexpr int W = 16, MR = 6, NV = 4;
  static V zero() { return _mm512_setzero_ps(); }
  static V set1(float a) { return _mm512_set1_ps(a); }
  static V load(const float* p) { return _mm512_loadu_ps(p); }
  static V loadn(const float* p, int n) { return _mm512_maskz_loadu_ps(__mmask16((1u << n) - 1), p); }
  static void store(float* p, V v) { _mm512_storeu_ps(p, v); }
  static void storen(float* p, V v, int n) { _mm512_mask_storeu_ps(p, __mmask16((1u << n) - 1), v); }
  static V fma(V a, V b, V c) { return _mm512_fmadd_ps(a, b, c); }
};
template <>
struct Simd<double> {
  using V = __m512d;
  static constexpr int W = 8, MR = 6, NV = 4;
  static V zero() { return _mm512_setzero_pd(); }
  static V set1(double a) { return _mm512_set1_pd(a); }
  static V load(const double* p) { return _mm512_loadu_pd(p); }
  static V loadn(const double* p, int n) { return _mm512_maskz_loadu_pd(__mmask8((1u << n) - 1), p); }
  static void store(double* p, V v) { _mm512_storeu_pd(p, v); }
  static void storen(double* p, V v, int n) { _mm512_mask_storeu_pd(p, __mmask8((1u << n) - 1), v); }
  static V fma(V a, V b, V c) { return _mm512_fmadd_pd(a, b, c); }
};
constexpr const char* kIsa = "avx512";
#elif defined(__AVX2__) && defined(__FMA__)
inline __m256i lane_mask(int n) { return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7)); }
inline __m256i lane_mask64(int n) { return _mm256_cmpgt_epi64(_mm256_set1_epi64x(n), _mm256_setr_epi64x(0, 1, 2, 3)); }
template <>
struct Simd<float> {
  using V = __m256;
  static constexpr int W = 8, MR = 6, NV = 2;
  static V zero() { return _mm256_setzero_ps(); }
  static V set1(float a) { return _mm256_set1_ps(a); }
  static V load(const float* p) { return _mm256_loadu_ps(p); }
  static V loadn(const float* p, int n) { return _mm256_maskload_ps(p, lane_mask(n)); }
  static void store(float* p, V v) { _mm256_storeu_ps(p, v); }
  static void storen(float* p, V v, int n) { _mm256_maskstore_ps(p, lane_mask(n), v); }
  static V fma(V a, V b, V c) { return _mm256_fmadd_ps(a, b, c); }
};
template <>
struct Simd<double> {
  using V = __m256d;
  static constexpr int W = 4, MR = 6, NV = 2;
  static V zero() { return _mm256_setzero_pd(); }
  static V set1(double a) { return _mm256_set1_pd(a); }
  static V load(const double* p) { return _mm256_loadu_pd(p); }
  static V loadn(const double* p, int n) { return _mm256_maskload_pd(p, lane_mask64(n)); }
  static void store(double* p, V v) { _mm256_storeu_pd(p, v); }
  static void storen(double* p, V v, int n) { _mm256_maskstore_pd(p, lane_mask64(n), v); }
  static V fma(V a, V b, V c) { return _mm256_fmadd_pd(a, b, c); }
};
constexpr const char* kIsa = "avx2";
#else
// Portable: a 16-byte vector of the compiler's vector extension; multiply then add (no fused form is
// assumed), so it computes the same expression as the wide forms up to the FMA's single rounding.
template <class S>
struct Simd {
  static constexpr int W = int(16 / sizeof(S)), MR = 4, NV = 2;
  typedef S V __attribute__((vector_size(16)));
  static V zero() { return V{}; }
  static V set1(S a) { return V{} + a; }
  static V load(const S* p) {
    V v;
    std::memcpy(&v, p, sizeof v);
    return v;
  }
  static V loadn(const S* p, int n) {
    V v{};
    for (int i = 0; i < n; ++i) v[i] = p[i];
    return v;
  }
  static void store(S* p, V v) { std::memcpy(p, &v, sizeof v); }
  static void storen(S* p, V v, int n) {
    for (int i = 0; i < n; ++i) p[i] = v[i];
  }
  static V fma(V a, V b, V c) { return a * b + c; }
};
constexpr const char* kIsa = "generic";
#endif

template <class S>
constexpr Index kPanel = Index(Simd<S>::W) * Simd<S>::NV;  // NR: columns of a full panel
constexpr Index kKc = 320;  // reduction block: the network's layers (K <= 295) in one, longer ones split
constexpr Index kMc = 256;  // row block: the rows of A that every panel reuses stay in L2

enum class Init { Zero, Bias, Accumulate };

// C[0:MR, 0:nvalid] (=, +=) sum_k a(r, k) b(k, :), b a panel of NV vectors per row. a(r, k) is
// a[r * lda + k] (A row-major) or a[k * lda + r] (A^T: the rows of the stored matrix are k).
template <class S, int MR, int NV, bool ARows>
void micro(const S* a, Index lda, const S* b, Index K, S* c, Index ldc, int nvalid, Init init, const S* bias) {
  using T = Simd<S>;
  using V = typename T::V;
  constexpr int W = T::W, NR = NV * W;
  V acc[MR][NV];
  for (int j = 0; j < NV; ++j) {
    const int nj = std::clamp(nvalid - j * W, 0, W);
    for (int r = 0; r < MR; ++r) {
      if (init == Init::Zero || nj == 0)
        acc[r][j] = T::zero();
      else if (init == Init::Bias)
        acc[r][j] = nj == W ? T::load(bias + j * W) : T::loadn(bias + j * W, nj);
      else
        acc[r][j] = nj == W ? T::load(c + r * ldc + j * W) : T::loadn(c + r * ldc + j * W, nj);
    }
  }
  for (Index k = 0; k < K; ++k) {
    V bv[NV];
    for (int j = 0; j < NV; ++j) bv[j] = T::load(b + k * NR + j * W);
    for (int r = 0; r < MR; ++r) {
      const V av = T::set1(ARows ? a[r * lda + k] : a[k * lda + r]);
      for (int j = 0; j < NV; ++j) acc[r][j] = T::fma(av, bv[j], acc[r][j]);
    }
  }
  for (int j = 0; j < NV; ++j) {
    const int nj = std::clamp(nvalid - j * W, 0, W);
    for (int r = 0; r < MR; ++r) {
      if (nj == W)
        T::store(c + r * ldc + j * W, acc[r][j]);
      else if (nj > 0)
        T::storen(c + r * ldc + j * W, acc[r][j], nj);
    }
  }
}

template <class S, bool ARows>
using MicroFn = void (*)(const S*, Index, const S*, Index, S*, Index, int, Init, const S*);

// Rows of a block for a panel of nv vectors: as many accumulators as the full panel, at most 8 rows.
template <class S>
constexpr int rows_for(int nv) {
  return std::min(Simd<S>::MR * Simd<S>::NV / nv, 8);
}
constexpr std::size_t kMaxRowsFloat = 8;

// micro-kernels for every panel width nv (1..NV vectors) and row count 1..rows_for(nv): [nv - 1][mr - 1].
template <class S, bool ARows, int NV, std::size_t... R>
constexpr std::array<MicroFn<S, ARows>, kMaxRowsFloat> row_table(std::index_sequence<R...>) {
  return {&micro<S, int(R) + 1, NV, ARows>...};
}
template <class S, bool ARows, std::size_t... J>
constexpr auto micro_table(std::index_sequence<J...>) {
  return std::array<std::array<MicroFn<S, ARows>, kMaxRowsFloat>, sizeof...(J)>{
      row_table<S, ARows, int(J) + 1>(std::make_index_sequence<std::size_t(rows_for<S>(int(J) + 1))>())...};
}
template <class S, bool ARows>
const auto kMicro = micro_table<S, ARows>(std::make_index_sequence<Simd<S>::NV>());

Index round_up(Index v, Index m) { return (v + m - 1) / m * m; }

// Panel p of a packed K x N matrix: its first column, width (rounded to the vector) and offset.
template <class S>
struct Panel {
  Index col, width, nvec, offset;
};
template <class S>
Panel<S> panel(Index p, Index K, Index N) {
  const Index NR = kPanel<S>, W = Simd<S>::W;
  const Index col = p * NR;
  const Index width = std::min(NR, round_up(N - col, W));
  return {col, width, width / W, col * K};
}

// C (m x n) (=, +=) op(A) B over packed panels (offsets as panel() gives them), in row blocks of kMc
// and reduction blocks of kKc.
template <class S, bool ARows>
void drive(S* C, Index ldc, const S* A, Index lda, Index m, const S* Bp, Index K, Index N, const S* bias, bool accumulate) {
  const Index np = (N + kPanel<S> - 1) / kPanel<S>;
  for (Index i0 = 0; i0 < m; i0 += kMc) {
    const Index i1 = std::min(m, i0 + kMc);
    for (Index p = 0; p < np; ++p) {
      const Panel<S> pn = panel<S>(p, K, N);
      const int nvalid = int(std::min(pn.width, N - pn.col));
      const Index MR = rows_for<S>(int(pn.nvec));
      for (Index i = i0; i < i1; i += MR) {
        const int mr = int(std::min<Index>(MR, i1 - i));
        const auto fn = kMicro<S, ARows>[std::size_t(pn.nvec - 1)][std::size_t(mr - 1)];
        S* c = C + i * ldc + pn.col;
        for (Index k0 = 0; k0 == 0 || k0 < K; k0 += kKc) {
          const Index kc = std::min(kKc, K - k0);
          const Init init = (k0 > 0 || accumulate) ? Init::Accumulate : bias ? Init::Bias : Init::Zero;
          // An empty reduction (K = 0) reads nothing of A, whose data may then be null.
          const S* a = K == 0 ? A : ARows ? A + i * lda + k0 : A + k0 * lda + i;
          fn(a, lda, Bp + pn.offset + k0 * pn.width, kc, c, ldc, nvalid, init, bias ? bias + pn.col : nullptr);
        }
      }
    }
  }
}

// Aligned scratch of n elements.
template <class S>
S* aligned_buffer(std::unique_ptr<S[]>& buf, Index n) {
  const Index extra = Index(64 / sizeof(S));
  buf.reset(new S[std::size_t(n + extra)]);
  const auto addr = reinterpret_cast<std::uintptr_t>(buf.get());
  return buf.get() + ((64 - addr % 64) % 64) / sizeof(S);
}

// Writes the panels of B (K x N, element (k, j) at src[k * sk + j * sj]) into out.
template <class S>
void pack_panels(S* out, const S* src, Index K, Index N, Index sk, Index sj) {
  const Index np = (N + kPanel<S> - 1) / kPanel<S>;
  for (Index p = 0; p < np; ++p) {
    const Panel<S> pn = panel<S>(p, K, N);
    const Index nv = std::min(pn.width, N - pn.col);
    S* o = out + pn.offset;
    for (Index k = 0; k < K; ++k, o += pn.width) {
      const S* s = src + k * sk + pn.col * sj;
      if (sj == 1) {
        std::copy(s, s + nv, o);
      } else {
        for (Index j = 0; j < nv; ++j) o[j] = s[j * sj];
      }
      std::fill(o + nv, o + pn.width, S(0));
    }
  }
}

template <class S>
Index packed_size(Index K, Index N) {
  if (N == 0) return 0;
  const Index np = (N + kPanel<S> - 1) / kPanel<S>;
  const Panel<S> last = panel<S>(np - 1, K, N);
  return last.offset + K * last.width;
}

}  // namespace

template <class S>
void PackedMatrix<S>::pack(const S* w, Index rows, Index cols, Index ld, bool transpose) {
  k_ = transpose ? cols : rows;
  n_ = transpose ? rows : cols;
  data_ = aligned_buffer(buf_, std::max<Index>(packed_size<S>(k_, n_), 1));
  // B(k, j) = W(j, k) = w[j * ld + k] (transpose) or W(k, j) = w[k * ld + j].
  if (transpose)
    pack_panels(data_, w, k_, n_, 1, ld);
  else
    pack_panels(data_, w, k_, n_, ld, 1);
}

template <class S>
void kernel_gemm(S* C, Index ldc, const S* A, Index lda, Index m, const PackedMatrix<S>& B, const S* bias, bool accumulate) {
  if (m == 0 || B.n() == 0) return;
  drive<S, true>(C, ldc, A, lda, m, B.data(), B.k(), B.n(), bias, accumulate);
}

template <class S>
void kernel_gemm_tn(S* C, Index ldc, const S* A, Index lda, const S* B, Index ldb, Index k, Index m, Index n, bool accumulate) {
  if (m == 0 || n == 0) return;
  std::unique_ptr<S[]> buf;
  S* bp = aligned_buffer(buf, std::max<Index>(packed_size<S>(k, n), 1));
  pack_panels(bp, B, k, n, ldb, 1);
  drive<S, false>(C, ldc, A, lda, m, bp, k, n, nullptr, accumulate);
}

template <class S>
void matmul_packed(Tensor<S>& C, const Eigen::Ref<const Tensor<S>>& A, const PackedMatrix<S>& B, const S* bias) {
  if (A.cols() != B.k())
    throw Error("matmul: inner dimensions differ (" + std::to_string(A.cols()) + " vs " + std::to_string(B.k()) + ")");
  C.resize(A.rows(), B.n());
  kernel_gemm(C.data(), C.cols(), A.data(), A.outerStride(), A.rows(), B, bias, false);
}

template <class S>
void matmul_tn(Eigen::Ref<Tensor<S>> C, const Eigen::Ref<const Tensor<S>>& A, const Eigen::Ref<const Tensor<S>>& B,
               bool accumulate) {
  if (A.rows() != B.rows() || C.rows() != A.cols() || C.cols() != B.cols())
    throw Error("matmul: A^T B of (" + std::to_string(A.rows()) + " x " + std::to_string(A.cols()) + ") and (" +
                std::to_string(B.rows()) + " x " + std::to_string(B.cols()) + ") into (" + std::to_string(C.rows()) +
                " x " + std::to_string(C.cols()) + ")");
  kernel_gemm_tn(C.data(), C.outerStride(), A.data(), A.outerStride(), B.data(), B.outerStride(), A.rows(), A.cols(),
                 B.cols(), accumulate);
}

const char* kernel_isa() { return kIsa; }
int kernel_float_lanes() { return Simd<float>::W; }

template class PackedMatrix<float>;
template class PackedMatrix<double>;
template void kernel_gemm(float*, Index, const float*, Index, Index, const PackedMatrix<float>&, const float*, bool);
template void kernel_gemm(double*, Index, const double*, Index, Index, const PackedMatrix<double>&, const double*, bool);
template void kernel_gemm_tn(float*, Index, const float*, Index, const float*, Index, Index, Index, Index, bool);
template void kernel_gemm_tn(double*, Index, const double*, Index, const double*, Index, Index, Index, Index, bool);
template void matmul_packed(Tensor<float>&, const Eigen::Ref<const Tensor<float>>&, const PackedMatrix<float>&, const float*);
template void matmul_packed(Tensor<double>&, const Eigen::Ref<const Tensor<double>>&, const PackedMatrix<double>&,
                            const double*);
template void matmul_tn(Eigen::Ref<Tensor<float>>, const Eigen::Ref<const Tensor<float>>&,
                        const Eigen::Ref<const Tensor<float>>&, bool);
template void matmul_tn(Eigen::Ref<Tensor<double>>, const Eigen::Ref<const Tensor<double>>&,
                        const Eigen::Ref<const Tensor<double>>&, bool);

}  // namespace mneu::ad
