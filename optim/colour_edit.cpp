#include "optim/colour_edit.hpp"

#include <cmath>

#include "autodiff/backward.hpp"
#include "autodiff/ops.hpp"
#include "core/error.hpp"
#include "mesh/colour_extraction.hpp"
#include "optim/adam.hpp"

namespace mneu::optim {

using Eigen::Index;

namespace {

std::uint64_t mix(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// Mean absolute colour error of the rendered pairs against the target, over painted / unpainted vertices.
void errors(const VisiblePairs& vp, const Mesh& target, const std::vector<std::uint8_t>& painted, double& ep, double& eu) {
  double sp = 0, su = 0, np = 0, nu = 0;
  for (std::size_t k = 0; k < vp.vertex.size(); ++k) {
    const Index i = vp.vertex[k];
    const double e = (vp.rgb.row(Index(k)) - target.C.row(i).head<3>()).cwiseAbs().mean();
    if (painted[std::size_t(i)]) sp += e, np += 1;
    else su += e, nu += 1;
  }
  ep = np > 0 ? sp / np : 0;
  eu = nu > 0 ? su / nu : 0;
}

}  // namespace

ColourEditReport colour_edit(NeusModel& model, const Mesh& target, const std::vector<std::uint8_t>& painted,
                             const std::vector<Camera>& cameras, const ColourEditOptions& opt) {
  using namespace ad;
  validate_mesh(target, "target mesh");
  if (!target.has_colors()) throw Error("target mesh", "", "has no vertex colours: a colour edit needs a painted mesh");
  if (painted.size() != std::size_t(target.V.rows())) throw Error("colour edit: one painted flag per vertex expected");
  // Camera augmentation: random cameras outside the object, facing the centre of the painted vertices.
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  double n = 0;
  for (Index i = 0; i < target.V.rows(); ++i)
    if (painted[std::size_t(i)]) centre += target.V.row(i).transpose().cast<double>(), n += 1;
  std::vector<Camera> cams = cameras;
  if (n > 0) {
    centre /= n;
    const int w = cams.empty() ? 256 : cams[0].width, h = cams.empty() ? 256 : cams[0].height;
    for (int k = 0; k < opt.aug_cameras; ++k) {
      const std::uint64_t s = mix(opt.seed * 1315423911ull + std::uint64_t(k) + 1);
      const double u = double(s >> 11) * 0x1.0p-53, v = double(mix(s) >> 11) * 0x1.0p-53;
      const double z = 2 * u - 1, phi = 2 * M_PI * v, r = std::sqrt(1 - z * z);
      const Eigen::Vector3d dir(r * std::cos(phi), r * std::sin(phi), z);
      const Eigen::Vector3d up = std::abs(dir.z()) > 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitZ();
      cams.push_back(look_at(centre + 2.5 * dir, centre, up, w, h, 0.9));
    }
  }
  if (cams.empty()) throw Error("colour edit: no cameras");
  RenderOptions ro = opt.render;
  ro.perturb = false;
  ColourExtractionOptions co;
  co.eps = opt.eps;
  co.render = ro;
  const Tensorf N = vertex_normals(target);
  const VisiblePairs vp = visible_pairs(model, target.V, N, cams, co);
  std::vector<Index> edited, other;
  for (std::size_t k = 0; k < vp.vertex.size(); ++k) (painted[std::size_t(vp.vertex[k])] ? edited : other).push_back(Index(k));
  if (vp.vertex.empty()) throw Error("colour edit: no camera sees any vertex of the target mesh");
  ColourEditReport rep;
  rep.pairs = std::int64_t(vp.vertex.size());
  rep.painted_pairs = std::int64_t(edited.size());
  errors(vp, target, painted, rep.painted_error_before, rep.unpainted_error_before);
  // Only the colour network trains.
  for (auto& p : model.params().all()) p.node->requires_grad = p.name().rfind("color.", 0) == 0;
  Adam adam(model.group("color."), AdamOptions{.lr = opt.lr});
  const int n_edit = edited.empty() ? 0 : std::max(int(std::ceil(opt.edited_fraction * float(opt.batch))), 1);
  for (int it = 0; it < opt.iters; ++it) {
    Tensorf rays(opt.batch, 6), tc(opt.batch, 3);
    for (int b = 0; b < opt.batch; ++b) {
      const std::uint64_t s = mix(mix(opt.seed + 17) + std::uint64_t(it) * 1000003ull + std::uint64_t(b));
      const std::vector<Index>& pool = (b < n_edit || other.empty()) && !edited.empty() ? edited : other;
      const Index k = pool[std::size_t(s % pool.size())];
      rays.row(b) = vp.rays.row(k);
      tc.row(b) = target.C.row(vp.vertex[std::size_t(k)]).head<3>();
    }
    adam.zero_grad();
    const TrainRender tr = render_rays_train(model, rays, ro, opt.seed + std::uint64_t(it));
    const Var<float> loss = scale(mean(square(sub(tr.rgb, constant(tc)))), opt.loss_weight);
    if (!std::isfinite(loss.item())) throw Error("colour edit: the loss became NaN at iteration " + std::to_string(it));
    backward(loss);
    adam.step();
  }
  for (auto& p : model.params().all()) p.node->requires_grad = true;
  // After: the same pairs rendered again.
  VisiblePairs after = vp;
  after.rgb = render_rays(model, vp.rays, ro).rgb;
  errors(after, target, painted, rep.painted_error_after, rep.unpainted_error_after);
  return rep;
}

}  // namespace mneu::optim
