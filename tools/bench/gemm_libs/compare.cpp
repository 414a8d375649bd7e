// The measurement behind the choice of mneu's network kernel (autodiff/kernel.hpp): each candidate runs
// the products of one 256-row chunk of the NeuS SDF network single-threaded, as it would inside one of
// mneu's TBB tasks, with the operands in cache; figures are GFLOP/s and the fraction of the FMA peak
// measured in the same run (core/sysinfo.hpp). Built and run by tools/bench/bench_gemm_libs.sh, not by
// the project's build: the libraries are only needed for this comparison.
#include <cblas.h>
#include <libxsmm.h>

#include <algorithm>
#include <cstdio>
#include <functional>
#include <vector>

// BLIS's typed API, declared here: its blis.h and OpenBLAS's cblas.h cannot be included together.
extern "C" {
typedef long dim_t;
typedef long inc_t;
typedef enum { BLIS_NO_TRANSPOSE_ = 0x0, BLIS_TRANSPOSE_ = 0x8 } trans_t_;
void bli_sgemm(trans_t_ transa, trans_t_ transb, dim_t m, dim_t n, dim_t k, const float* alpha, const float* a, inc_t rsa,
               inc_t csa, const float* b, inc_t rsb, inc_t csb, const float* beta, float* c, inc_t rsc, inc_t csc);
void bli_thread_set_num_threads(dim_t n);
}

#include <mneu/autodiff/kernel.hpp>
#include <mneu/core/sysinfo.hpp>

using mneu::Tensorf;
using Index = Eigen::Index;

namespace {

double fastest(int reps, const std::function<void()>& f) {
  f();
  double best = 1e30;
  for (int i = 0; i < reps; ++i) {
    const double t0 = mneu::now_seconds();
    f();
    best = std::min(best, mneu::now_seconds() - t0);
  }
  return best;
}

struct Shape {
  const char* name;
  Index m, n, k;
  bool tn;  // C = A^T B (the weight gradient: reduction over the chunk's rows)
};

}  // namespace

int main() {
  openblas_set_num_threads(1);
  bli_thread_set_num_threads(1);
  libxsmm_init();
  const double peak = mneu::fma_peak_gflops(1, 0.5);
  std::printf("single thread, one 256-row chunk, operands in cache, fastest of 200; FMA peak (%s) %.1f GFLOP/s\n",
              mneu::fma_peak_isa(), peak);
  const Shape shapes[] = {{"layer 0   z = p W^T (39 -> 256)", 256, 256, 39, false},
                          {"hidden    z = p W^T (256 -> 256)", 256, 256, 256, false},
                          {"pre-skip  z = p W^T (256 -> 217)", 256, 217, 256, false},
                          {"last      z = p W^T (256 -> 257)", 256, 257, 256, false},
                          {"gradient  dW = zbar^T p (256 x 256)", 256, 256, 256, true}};
  std::printf("%-38s %8s %8s %8s %8s %8s   (GFLOP/s; fraction of peak below)\n", "product", "Eigen", "OpenBLAS", "BLIS",
              "libxsmm", "mneu");
  for (const Shape& s : shapes) {
    // Forward: A (m x k) activations, W (n x k) weights. Gradient: A (k x m) = zbar, B (k x n) = p.
    const Tensorf A = s.tn ? Tensorf(Tensorf::Random(s.k, s.m)) : Tensorf(Tensorf::Random(s.m, s.k));
    const Tensorf W = s.tn ? Tensorf(Tensorf::Random(s.k, s.n)) : Tensorf(Tensorf::Random(s.n, s.k));
    const Tensorf Wt = W.transpose();  // libxsmm's column-major view wants the weights pre-transposed, as mneu packs them
    Tensorf C(s.m, s.n);
    const float one = 1.f, zero = 0.f;
    const double flops = 2.0 * s.m * s.n * s.k;
    std::vector<double> g;
    auto rate = [&](const std::function<void()>& f) { g.push_back(flops / fastest(200, f) * 1e-9); };
    if (s.tn) {
      rate([&] { C.noalias() = A.transpose() * W; });
      rate([&] { cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, int(s.m), int(s.n), int(s.k), 1.f, A.data(), int(s.m),
                             W.data(), int(s.n), 0.f, C.data(), int(s.n)); });
      rate([&] { bli_sgemm(BLIS_TRANSPOSE_, BLIS_NO_TRANSPOSE_, s.m, s.n, s.k, &one, A.data(), s.m, 1, W.data(), s.n, 1, &zero,
                           C.data(), s.n, 1); });
      // Column-major: C^T (n x m) = B^T (n x k) A (k x m): B row-major is B^T column-major; A needs a transpose.
      const Tensorf At = A.transpose();
      const libxsmm_blasint m = s.n, n = s.m, k = s.k, lda = s.n, ldb = s.k, ldc = s.n;
      const libxsmm_smmfunction f = libxsmm_smmdispatch(m, n, k, &lda, &ldb, &ldc, &one, &zero, nullptr, nullptr);
      if (f)
        rate([&] { f(W.data(), At.data(), C.data()); });
      else
        g.push_back(0);
      rate([&] { mneu::ad::matmul_tn<float>(C, A, W, false); });
    } else {
      rate([&] { C.noalias() = A * W.transpose(); });
      rate([&] { cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, int(s.m), int(s.n), int(s.k), 1.f, A.data(), int(s.k),
                             W.data(), int(s.k), 0.f, C.data(), int(s.n)); });
      rate([&] { bli_sgemm(BLIS_NO_TRANSPOSE_, BLIS_TRANSPOSE_, s.m, s.n, s.k, &one, A.data(), s.k, 1, W.data(), s.k, 1, &zero,
                           C.data(), s.n, 1); });
      // Column-major: C^T (n x m) = W (n x k) A^T (k x m); W is Wt row-major, A row-major is A^T column-major.
      const libxsmm_blasint m = s.n, n = s.m, k = s.k, lda = s.n, ldb = s.k, ldc = s.n;
      const libxsmm_smmfunction f = libxsmm_smmdispatch(m, n, k, &lda, &ldb, &ldc, &one, &zero, nullptr, nullptr);
      if (f)
        rate([&] { f(Wt.data(), A.data(), C.data()); });
      else
        g.push_back(0);
      const mneu::ad::PackedMatrix<float> Wp(W, true);  // packed once per pass in mneu
      rate([&] { mneu::ad::kernel_gemm<float>(C.data(), s.n, A.data(), s.k, s.m, Wp, nullptr, false); });
    }
    std::printf("%-38s", s.name);
    for (double v : g) std::printf(" %8.1f", v);
    std::printf("\n%-38s", "");
    for (double v : g) std::printf(" %8.2f", v / peak);
    std::printf("\n");
  }
  libxsmm_finalize();
  return 0;
}
