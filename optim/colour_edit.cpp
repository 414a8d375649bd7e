#include <mneu/optim/colour_edit.hpp>

#include <mneu/core/sysinfo.hpp>
#include <mneu/optim/colour_editor.hpp>

namespace mneu::optim {

// Sec. 3.4, colour editing: the density frozen, iterate {render a batch of the supervising pairs from
// the cache, compare with the target colours (L2), update the colour network}.
ColourEditReport colour_edit(NeusModel& model, const Mesh& target, const std::vector<std::uint8_t>& painted,
                             const std::vector<Camera>& cameras, const ColourEditOptions& opt,
                             const std::function<void(const ColourEditProgress&)>& progress) {
  ColourEditor editor(model, target, painted, cameras, opt);
  const double t0 = now_seconds();
  for (int it = 0; it < opt.iters; ++it) {
    const ColourStep s = editor.step();
    if (progress) progress({it + 1, opt.iters, s.loss});
  }
  const double per_iter = opt.iters > 0 ? (now_seconds() - t0) / opt.iters : 0;
  ColourEditReport rep = editor.finish();
  rep.seconds_per_iter = per_iter;
  return rep;
}

}  // namespace mneu::optim
