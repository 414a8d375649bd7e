// mneu gradcheck: finite-difference checks of every op, first and second order.
#include <cstdio>

#include <mneu/autodiff/gradcheck.hpp>
#include <mneu/core/error.hpp>
#include "common.hpp"
#include "options.hpp"

namespace mneu::cli {
namespace gradcheck_cmd {  // named: the CLI is a unity build

struct Opts {
  std::string op;
  bool list = false;
  double eps = 1e-6, atol = 1e-5, rtol = 1e-3;
};

int run(const Opts& o, const Globals& g) {
  ad::CheckOptions co{o.eps, o.atol, o.rtol, unsigned(g.seed + 1)};
  int failed = 0, ran = 0;
  if (o.list) {
    for (const auto& c : ad::op_checks()) std::printf("%s\n", c.name.c_str());
    return 0;
  }
  std::printf("%-34s %5s %12s %12s %8s  %s\n", "op", "order", "max_abs", "max_rel", "elems", "result");
  for (const auto& c : ad::op_checks()) {
    if (!o.op.empty() && c.name != o.op && c.name.rfind(o.op + "/", 0) != 0) continue;
    for (const auto& r : c.run(co)) {
      ++ran;
      if (!r.pass) ++failed;
      std::printf("%-34s %5d %12.3e %12.3e %8ld  %s\n", r.name.c_str(), r.order, r.max_abs, r.max_rel, r.elements,
                  r.pass ? "pass" : "FAIL");
    }
  }
  if (ran == 0) throw UsageError("no op named '" + o.op + "' (mneu gradcheck --list shows them)");
  std::printf("%d checks, %d passed, %d failed (eps %.0e, atol %.0e, rtol %.0e)\n", ran, ran - failed, failed, o.eps,
              o.atol, o.rtol);
  return failed ? 1 : 0;
}

Register reg("gradcheck", "check every op's gradient (and gradient of gradient) against finite differences",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               opt(sub, "--op", o->op, "run only this op (or op family, e.g. 'matmul'; --list shows them)");
               flag(sub, "--list", o->list, "list the op checks");
               opt(sub, "--eps", o->eps, "finite-difference step").above(0);
               opt(sub, "--atol", o->atol, "absolute tolerance").min(0);
               opt(sub, "--rtol", o->rtol, "relative tolerance").min(0);
               examples(sub, {"mneu gradcheck", "mneu gradcheck --op fused_mlp", "mneu gradcheck --list"});
               return [o, &g] { return run(*o, g); };
             });

}  // namespace gradcheck_cmd
}  // namespace mneu::cli
