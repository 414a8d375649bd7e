// mneu bench highres: high-resolution extraction in bounded memory (extract/highres.hpp) on the reference
// network (NeuS 8 x 256, geometric init) or a given model: time, nodes evaluated, peak RSS, and a
// watertightness check of the result, per resolution.
#include <algorithm>
#include <cstdio>
#include <memory>

#include <nlohmann/json.hpp>

#include <mneu/core/sysinfo.hpp>
#include <mneu/field/model.hpp>
#include <mneu/extract/highres.hpp>
#include <mneu/mesh/topology.hpp>
#include "../cli/common.hpp"
#include "../cli/io_util.hpp"
#include "../cli/options.hpp"

namespace mneu::cli {
namespace bench_highres_cmd {  // named: the CLI is a unity build

struct HighresBenchOpts {
  std::vector<int> res{512, 1024};
  std::string model;
  int coarse_step = 0;
  bool json = false;
  bool analytic = false;  // a sphere of radius 0.5 (the geometric init's surface) instead of the network
};

// Resolutions run in increasing order, so the peak RSS after each (the process peak so far) is that
// resolution's peak. "extract peak" is read before the topology check, which needs memory of its own.
int bench_highres(const HighresBenchOpts& o, const Globals& g) {
  const NeusModel model = o.model.empty() ? NeusModel(ModelConfig::neus(), g.seed) : load_model_arg(o.model, std::nullopt);
  std::vector<int> res = o.res;
  std::sort(res.begin(), res.end());
  nlohmann::json j;
  if (!o.json)
    std::printf("%6s %5s %14s %12s %10s %10s %9s %10s %16s %14s %10s %6s\n", "N", "step", "grid nodes", "evaluated",
                "vertices", "faces", "time s", "nodes/s", "extract peak MB", "check peak MB", "watertight", "euler");
  for (int n : res) {
    const RegularGrid grid = make_grid(n, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
    HighresOptions ho;
    ho.coarse_step = o.coarse_step;
    HighresStats st;
    const double t0 = now_seconds();
    const SdfBatchFn sphere = [](const Tensorf& p, float* out) {
      for (Eigen::Index i = 0; i < p.rows(); ++i) out[i] = p.row(i).norm() - 0.5f;
    };
    const MarchingTetsResult r = o.analytic ? extract_highres(sphere, grid, ho, &st) : extract_highres(model, grid, ho, &st);
    const double t1 = now_seconds();
    const double peak = double(peak_rss_bytes()) / 1048576.0;
    const TopologyReport t = topology_report(r.V, r.F);
    const double peak2 = double(peak_rss_bytes()) / 1048576.0;
    const std::int64_t evaluated = st.coarse_nodes + st.fine_evaluated;
    if (o.json) {
      j[std::to_string(n)] = {{"coarse_step", st.coarse_step}, {"grid_nodes", grid.num_nodes()},
                              {"coarse_nodes", st.coarse_nodes}, {"fine_evaluated", st.fine_evaluated},
                              {"active_cells", st.active_cells}, {"cells", st.cells}, {"mixed_cubes", st.mixed_cubes},
                              {"vertices", r.V.rows()}, {"faces", r.F.rows()}, {"seconds", t1 - t0},
                              {"extract_peak_rss_mb", peak}, {"check_peak_rss_mb", peak2},
                              {"watertight", t.watertight}, {"euler", t.euler}, {"components", t.components},
                              {"duplicate_vertices", t.duplicate_vertices}};
    } else {
      std::printf("%6d %5d %14lld %12lld %10lld %10lld %9.1f %10.3g %16.0f %14.0f %10s %6lld\n", n, st.coarse_step,
                  (long long)grid.num_nodes(), (long long)evaluated, (long long)r.V.rows(), (long long)r.F.rows(), t1 - t0,
                  double(evaluated) / (t1 - t0), peak, peak2, t.watertight ? "yes" : "NO", (long long)t.euler);
      std::fflush(stdout);
    }
  }
  if (o.json) std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

RegisterBench reg_highres("highres", "high-resolution extraction in bounded memory: time, peak RSS, watertightness",
                          [](CLI::App& sub, Globals& g) -> Runner {
                            auto o = std::make_shared<HighresBenchOpts>();
                            opt(sub, "--res", o->res, "grid resolutions (run in increasing order)").list().range(2, 4096);
                            opt(sub, "--model", o->model, "a model file instead of the reference network");
                            opt(sub, "--coarse-step", o->coarse_step, "fine cells per coarse cell (0: 4 up to 1024, 8 above)")
                                .range(0, 64);
                            flag(sub, "--json", o->json, "print JSON");
                            flag(sub, "--analytic", o->analytic, "an analytic sphere (radius 0.5) instead of the network: "
                                 "the pipeline's own time and memory without the network's cost");
                            examples(sub, {"mneu --threads 2 bench highres --res 512,1024,2048",
                                           "mneu bench highres --res 1024 --analytic"});
                            return [o, &g]() { return bench_highres(*o, g); };
                          });

}  // namespace bench_highres_cmd
}  // namespace mneu::cli
