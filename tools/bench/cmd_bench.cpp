// mneu bench: benchmarks that print figures (never run as tests). `mneu bench mlp` times the NeuS SDF
// network (39 -> 256 x 8, skip at 4 -> 257, softplus beta 100, weight norm) against a plain GEMM of
// the same shapes and the FMA peak, both measured in the same run.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <string>

#include <nlohmann/json.hpp>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/fused_mlp.hpp>
#include <mneu/autodiff/kernel.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/chamfer.hpp>
#include <mneu/extract/extract.hpp>
#include "../cli/common.hpp"
#include "../cli/options.hpp"

namespace mneu::cli {
namespace bench_cmd {  // named: the CLI is a unity build

using namespace mneu::ad;

struct MlpOpts {
  int batch = 8192;
  int reps = 5;
  bool json = false;
  bool fastest = false;
  std::string clock = "wall";
};

// The median of reps timed calls (fastest: the fastest one, the least disturbed on a shared machine).
// cpu_threads > 0: the process's CPU time divided by that many threads instead of the wall clock (on a
// machine shared with other work, the time this process ran; on an idle one, the same as the wall
// clock for threads kept busy).
template <class F>
double timed_seconds(int reps, bool fastest, int cpu_threads, F&& f) {
  f();  // warm-up
  std::vector<double> t;
  auto clock = [&] { return cpu_threads > 0 ? process_cpu_seconds() / cpu_threads : now_seconds(); };
  for (int i = 0; i < reps; ++i) {
    const double t0 = clock();
    f();
    t.push_back(clock() - t0);
  }
  std::sort(t.begin(), t.end());
  return fastest ? t.front() : t[t.size() / 2];
}

int bench_mlp(const MlpOpts& o, const Globals& g) {
  const MlpSpec spec = MlpSpec::neus_sdf();
  const int L = spec.layers();
  std::mt19937_64 rng(g.seed + 1);
  std::normal_distribution<float> n01(0, 1);
  std::vector<Var<float>> gs, vs, bs;
  double flops_fwd = 0;
  for (int l = 0; l < L; ++l) {
    Tensor<float> v(spec.dims[l], spec.in_dim(l));
    for (Eigen::Index i = 0; i < v.size(); ++i) v.data()[i] = n01(rng) * std::sqrt(2.f / float(spec.dims[l]));
    Tensor<float> gg = v.rowwise().norm();
    vs.push_back(param(std::move(v)));
    gs.push_back(param(std::move(gg)));
    bs.push_back(param(Tensor<float>(Tensor<float>::Zero(1, spec.dims[l]))));
    flops_fwd += 2.0 * o.batch * spec.in_dim(l) * spec.dims[l];
  }
  Tensor<float> x(o.batch, 3);
  std::uniform_real_distribution<float> u(-1, 1);
  for (Eigen::Index i = 0; i < x.size(); ++i) x.data()[i] = u(rng);
  const Var<float> xv = constant(x);

  // The references: the FMA peak of this build's vectors on `threads` threads (a register-only loop,
  // core/sysinfo.hpp), and one plain GEMM per layer over the whole batch, split in equal row blocks per
  // thread, by Eigen and by mneu's kernel (autodiff/kernel.hpp, weights packed once).
  std::vector<Tensor<float>> P, W, Z(L);
  std::vector<PackedMatrix<float>> Wp;
  for (int l = 0; l < L; ++l) {
    P.push_back(Tensor<float>::Random(o.batch, spec.in_dim(l)));
    W.push_back(Tensor<float>::Random(spec.dims[l], spec.in_dim(l)));
    Wp.emplace_back(W.back(), true);
    Z[l].resize(o.batch, spec.dims[l]);
  }
  const int threads = current_threads();
  const int cpu = o.clock == "cpu" ? threads : 0;
  // With the CPU-time clock the peak is one thread's loop times the threads: a wall-clock loop on all of
  // them at once measures only what a shared machine grants at that moment.
  auto measure_peak = [&] { return cpu ? threads * fma_peak_gflops(1) : fma_peak_gflops(threads); };
  const double peak0 = measure_peak();
  const std::size_t block = (std::size_t(o.batch) + threads - 1) / threads;
  auto layer_gemms = [&](bool kernel) {
    for (int l = 0; l < L; ++l)
      parallel_chunks(std::size_t(o.batch), block, [&](std::size_t b, std::size_t e, std::size_t) {
        const Eigen::Index r0 = Eigen::Index(b), n = Eigen::Index(e - b);
        if (kernel)
          kernel_gemm<float>(Z[l].data() + r0 * Z[l].cols(), Z[l].cols(), P[l].data() + r0 * P[l].cols(), P[l].cols(), n,
                             Wp[l], nullptr, false);
        else
          Z[l].middleRows(r0, n).noalias() = P[l].middleRows(r0, n) * W[l].transpose();
      });
  };
  const double t_gemm = timed_seconds(o.reps, o.fastest, cpu, [&] { layer_gemms(false); });
  const double t_kernel = timed_seconds(o.reps, o.fastest, cpu, [&] { layer_gemms(true); });

  std::vector<Tensor<float>> Wn, Bn;
  for (int l = 0; l < L; ++l) {
    Wn.push_back(weight_norm(gs[l], vs[l]).value());
    Bn.push_back(bs[l].value());
  }
  Tensor<float> out;
  const double t_fwd = timed_seconds(o.reps, o.fastest, cpu, [&] { mlp_infer(spec, Wn, Bn, x, false, out); });
  auto zero = [&] {
    for (auto* set : {&gs, &vs, &bs})
      for (auto& p : *set) p.zero_grad();
  };
  auto weights = [&] {
    std::vector<Var<float>> w;
    for (int l = 0; l < L; ++l) w.push_back(weight_norm(gs[l], vs[l]));
    return w;
  };
  const double t_fb = timed_seconds(o.reps, o.fastest, cpu, [&] {
    zero();
    auto y = fused_mlp(spec, xv, weights(), bs, false);
    backward(sum(slice_cols(y, 0, 1)));
  });
  const double t_eik = timed_seconds(o.reps, o.fastest, cpu, [&] {
    zero();
    auto y = fused_mlp(spec, xv, weights(), bs, true);
    auto gr = slice_cols(y, spec.d_out(), 3);
    backward(mean(square(add_scalar(rownorm(gr), -1.f))));
  });

  const double peak = std::max(peak0, measure_peak());  // best of before and after the passes

  // Nominal FLOPs: forward F; forward+backward 3F (forward, dX, dW); Eikonal 6F (forward, input-gradient
  // pass, its two adjoint products, and the ordinary two).
  const double gemm_gflops = flops_fwd / t_gemm * 1e-9;
  struct Row {
    const char* name;
    double t, flops;
  } rows[] = {{"Eigen GEMM (same shapes)", t_gemm, flops_fwd},
              {"kernel GEMM (same shapes)", t_kernel, flops_fwd},
              {"forward (inference)", t_fwd, flops_fwd},
              {"forward+backward", t_fb, 3 * flops_fwd},
              {"eikonal (2nd order)", t_eik, 6 * flops_fwd}};
  if (o.json) {
    nlohmann::json j;
    j["batch"] = o.batch;
    j["threads"] = threads;
    j["statistic"] = o.fastest ? "fastest" : "median";
    j["clock"] = o.clock;
    j["kernel_isa"] = kernel_isa();
    j["fma_peak_gflops"] = peak;
    j["peak_rss_mb"] = double(peak_rss_bytes()) / 1048576.0;
    for (const auto& r : rows) {
      j["passes"][r.name] = {{"seconds", r.t},
                             {"points_per_s", o.batch / r.t},
                             {"gflops", r.flops / r.t * 1e-9},
                             {"fraction_of_peak", r.flops / r.t * 1e-9 / peak},
                             {"fraction_of_gemm", r.flops / r.t * 1e-9 / gemm_gflops}};
    }
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
  }
  std::printf("NeuS SDF network 39 -> 256 x 8 (skip 4) -> 257, batch %d, threads %d, %s of %d, %s clock\n", o.batch,
              threads, o.fastest ? "fastest" : "median", o.reps, cpu ? "CPU-time" : "wall");
  std::printf("FMA peak (%s, register-only loop %s, same run): %.1f GFLOP/s\n", fma_peak_isa(),
              cpu ? "on one thread, times the threads" : "on all threads at once", peak);
  std::printf("%-26s %10s %14s %10s %9s %10s\n", "pass", "ms", "points/s", "GFLOP/s", "of peak", "of Eigen");
  for (const auto& r : rows)
    std::printf("%-26s %10.2f %14.0f %10.1f %9.2f %10.2f\n", r.name, r.t * 1e3, o.batch / r.t, r.flops / r.t * 1e-9,
                r.flops / r.t * 1e-9 / peak, r.flops / r.t * 1e-9 / gemm_gflops);
  std::printf("peak RSS %.0f MB\n", double(peak_rss_bytes()) / 1048576.0);
  return 0;
}

struct ExtractOpts {
  std::vector<int> res{64, 128, 256};
  bool json = false, full = false;
};

// One geometry step at each resolution on the reference network (geometric init): evaluate the grid,
// marching tets, Chamfer to a fixed target (a sphere of radius 0.4, 100k points), dL/dV -> node values ->
// the SDF parameters. Resolutions run in increasing order, so the peak RSS printed after each is that
// resolution's peak (the process peak so far).
int bench_extract(const ExtractOpts& o, const Globals& g) {
  using namespace mneu::ad;
  const NeusModel model(ModelConfig::neus(), g.seed);
  Tensorf target(100000, 3);
  for (Eigen::Index i = 0; i < target.rows(); ++i) {
    // Fibonacci sphere: deterministic and even.
    const double z = 1 - 2 * (double(i) + 0.5) / double(target.rows()), r = std::sqrt(1 - z * z);
    const double phi = double(i) * M_PI * (3 - std::sqrt(5.0));
    target.row(i) << float(0.4 * r * std::cos(phi)), float(0.4 * r * std::sin(phi)), float(0.4 * z);
  }
  const KdTree<float> tree(target);
  const Var<float> Q = constant(target);
  nlohmann::json j;
  if (!o.json)
    std::printf("%6s %10s %10s %10s %10s %10s %10s %10s %10s %12s\n", "N", "nodes", "evaluated", "verts", "eval s", "mtets s",
                "chamfer s", "backward s", "step s", "peak RSS MB");
  std::vector<int> res = o.res;
  std::sort(res.begin(), res.end());
  for (int n : res) {
    const RegularGrid grid = make_grid(n, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
    const double t0 = now_seconds();
    BandStats bs;
    const std::vector<float> values = o.full ? evaluate_grid(model, grid) : evaluate_grid_banded(model, grid, 4, 1.5f, &bs);
    const std::int64_t evaluated = o.full ? grid.num_nodes() : bs.coarse_nodes + bs.fine_evaluated;
    const double t1 = now_seconds();
    const MarchingTetsResult r = marching_tets(grid, values.data(), 0.f);
    const double t2 = now_seconds();
    const Var<float> V = param(Tensorf(r.V));
    const Var<float> L = chamfer(V, Q, tree, ChamferReduction::Mean);
    const Tensorf dV = grad(std::vector<Var<float>>{L}, std::vector<Var<float>>{V})[0].value();
    const double t3 = now_seconds();
    const SparseNodeGrad ng = marching_tets_backward(grid, values.data(), 0.f, r, dV);
    const_cast<NeusModel&>(model).params().zero_grad();
    backprop_nodes(model, ng, [&](std::int64_t i) { return grid.node(i); });
    const double t4 = now_seconds();
    const double rss = double(peak_rss_bytes()) / 1048576.0;
    if (o.json) {
      j[std::to_string(n)] = {{"nodes", grid.num_nodes()}, {"evaluated", evaluated}, {"vertices", r.V.rows()}, {"backprop_nodes", ng.node.size()},
                              {"eval_s", t1 - t0}, {"marching_tets_s", t2 - t1}, {"chamfer_s", t3 - t2},
                              {"backward_s", t4 - t3}, {"step_s", t4 - t0}, {"peak_rss_mb", rss}};
    } else {
      std::printf("%6d %10lld %10lld %10lld %10.2f %10.2f %10.2f %10.2f %10.2f %12.0f\n", n, (long long)grid.num_nodes(),
                  (long long)evaluated, (long long)r.V.rows(), t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0, rss);
      std::fflush(stdout);
    }
  }
  if (o.json) std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

RegisterBench reg_mlp("mlp", "NeuS SDF network: forward, forward+backward, Eikonal vs GEMM",
                      [](CLI::App& mlp, Globals& g) -> Runner {
                        auto o = std::make_shared<MlpOpts>();
                        opt(mlp, "--batch", o->batch, "points per batch").min(1);
                        opt(mlp, "--reps", o->reps, "timed repetitions (median)").min(1);
                        flag(mlp, "--json", o->json, "print JSON");
                        flag(mlp, "--fastest", o->fastest, "report the fastest repetition, not the median (on a shared "
                             "machine: the least disturbed one)");
                        opt(mlp, "--clock", o->clock, "wall, or cpu: the process's CPU time per thread (on a shared "
                            "machine, the time the bench actually ran)").choices({{"wall"}, {"cpu"}});
                        examples(mlp, {"mneu --threads 2 bench mlp", "mneu --threads 2 bench mlp --batch 65536 --json",
                                       "mneu --threads 2 bench mlp --fastest --clock cpu"});
                        return [o, &g]() { return bench_mlp(*o, g); };
                      });

RegisterBench reg_extract("extract", "reference network: grid evaluation, marching tets, one geometry step",
                          [](CLI::App& ex, Globals& g) -> Runner {
                            auto eo = std::make_shared<ExtractOpts>();
                            opt(ex, "--res", eo->res, "grid resolutions").list().min(2);
                            flag(ex, "--json", eo->json, "print JSON");
                            flag(ex, "--full", eo->full, "evaluate every grid node (default: the narrow band, extract/extract.hpp)");
                            examples(ex, {"mneu --threads 2 bench extract --res 64,128,256"});
                            return [eo, &g]() { return bench_extract(*eo, g); };
                          });

Register reg("bench", "benchmarks: figures printed, not tests", [](CLI::App& sub, Globals& g) -> Runner {
  sub.require_subcommand(1);
  auto runners = std::make_shared<std::vector<std::pair<CLI::App*, Runner>>>();
  for (auto& b : bench_registry()) {
    CLI::App* s = sub.add_subcommand(b.name, b.help);
    s->fallthrough();
    runners->emplace_back(s, b.setup(*s, g));
  }
  examples(sub, {"mneu --threads 2 bench mlp", "mneu help bench edit"});
  return [runners]() -> int {
    // A bench can run for hours and prints each figure as it is measured: line-buffered, a log written
    // to a file or a pipe shows them as they come, not at exit.
    std::setvbuf(stdout, nullptr, _IOLBF, 0);
    for (auto& [s, run] : *runners)
      if (s->parsed()) return run();
    return 2;
  };
});

}  // namespace bench_cmd
}  // namespace mneu::cli
