#include <mneu/optim/fit_scene.hpp>

#include <cmath>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/random.hpp>
#include <mneu/optim/adam.hpp>
#include <mneu/optim/train_only.hpp>

namespace mneu::optim {

using Eigen::Index;
using Eigen::Vector3d;

namespace {

// The counter-based stream of core/random.hpp keyed by (seed, stage, step), so a step's points do not
// depend on how many were drawn before; with the draws the fitting needs.
struct Stream {
  Random r;
  Stream(std::uint64_t seed, std::uint64_t stage, std::uint64_t step) : r(seed, stage, step) {}
  double uniform() { return r.uniform(); }  // [0, 1)
  double normal() {                                                // Box-Muller
    const double u = 1.0 - uniform(), v = uniform();
    return std::sqrt(-2.0 * std::log(u)) * std::cos(6.283185307179586 * v);
  }
  Vector3d in_cube() { return Vector3d(2 * uniform() - 1, 2 * uniform() - 1, 2 * uniform() - 1); }
  Vector3d direction() {
    Vector3d d(normal(), normal(), normal());
    const double n = d.norm();
    return n > 0 ? Vector3d(d / n) : Vector3d::UnitZ();
  }
};

// A point on the scene's surface: a uniform point of the cube outside the scene, moved along the exact
// normal onto it (the closest point of the nearest primitive, which lies on the union's surface for an
// outside point: were it inside another primitive, that one would be nearer).
Vector3d surface_point(const ProceduralScene& scene, Stream& r) {
  for (int t = 0; t < 64; ++t) {
    const Vector3d x = r.in_cube();
    const double s = scene.sdf(x);
    if (s <= 0) continue;
    return x - s * scene.normal(x);
  }
  throw Error("fit_scene: no point outside the scene found in the cube");
}

// sdf_batch points (3/4 near the surface, 1/4 uniform) and their exact SDF.
void sdf_batch(const ProceduralScene& scene, const FitSceneOptions& o, Stream& r, Tensorf& P, Tensorf& y) {
  P.resize(o.sdf_batch, 3);
  y.resize(o.sdf_batch, 1);
  const int n_near = o.sdf_batch * 3 / 4;
  for (int i = 0; i < o.sdf_batch; ++i) {
    Vector3d x;
    if (i < n_near) {
      const Vector3d q = surface_point(scene, r);
      x = q + double(o.near_sigma) * r.normal() * scene.normal(q);
    } else {
      x = r.in_cube();
    }
    P.row(i) = x.cast<float>().transpose();
    y(i, 0) = float(scene.sdf(x));
  }
}

// color_batch surface points, view directions on the normal's hemisphere (d . n < 0: looking at the
// surface), and the albedo there.
void color_batch(const ProceduralScene& scene, const FitSceneOptions& o, Stream& r, Tensorf& P, Tensorf& D, Tensorf& C) {
  P.resize(o.color_batch, 3);
  D.resize(o.color_batch, 3);
  C.resize(o.color_batch, 3);
  for (int i = 0; i < o.color_batch; ++i) {
    const Vector3d q = surface_point(scene, r);
    const Vector3d n = scene.normal(q);
    Vector3d d = r.direction();
    if (d.dot(n) > 0) d = -d;
    P.row(i) = q.cast<float>().transpose();
    D.row(i) = d.cast<float>().transpose();
    C.row(i) = scene.color(q).cast<float>().transpose();
  }
}

}  // namespace

FitSceneReport fit_scene(NeusModel& model, const ProceduralScene& scene, const FitSceneOptions& opt,
                         const std::function<void(const FitSceneProgress&)>& progress) {
  using namespace ad;
  if (opt.sdf_iters < 0 || opt.color_iters < 0 || opt.sdf_batch < 4 || opt.color_batch < 1)
    throw Error("fit_scene: iterations must be >= 0 and batches >= 4 (SDF) and >= 1 (colour)");
  if (!(opt.inv_s > 0) || !std::isfinite(opt.inv_s)) throw Error("fit_scene: inv_s must be a positive number");
  Tensorf P, y, D, C;
  {  // 1. the SDF network
    TrainOnly only(model, NeusModel::kSdf);
    Adam adam(model.group(NeusModel::kSdf), AdamOptions{.lr = opt.sdf_lr});
    adam.set_schedule(neus_schedule(std::max<long>(1, opt.sdf_iters / 20), std::max<long>(1, opt.sdf_iters)));
    for (long it = 0; it < opt.sdf_iters; ++it) {
      Stream r(opt.seed, 1, std::uint64_t(it));
      sdf_batch(scene, opt, r, P, y);
      adam.zero_grad();
      const SdfOutput so = model.sdf_forward(constant(P), false, false);
      const Var<float> L = mean(abs(sub(so.sdf, constant(y))));
      if (!std::isfinite(L.item())) throw Error("fit_scene: the SDF loss became NaN or Inf at iteration " + std::to_string(it));
      backward(L);
      adam.step();
      if (progress) progress({"sdf", it + 1, opt.sdf_iters, L.item()});
    }
  }
  {  // 2. colour and SDF networks together: the colour network reads the SDF network's features, which
     //    must learn to carry the albedo (as in NeuS training); the SDF term keeps the geometry.
    std::vector<Var<float>> params = model.group(NeusModel::kSdf);
    for (const auto& p : model.group(NeusModel::kColor)) params.push_back(p);
    Adam adam(params, AdamOptions{.lr = opt.color_lr});
    adam.set_schedule(neus_schedule(std::max<long>(1, opt.color_iters / 20), std::max<long>(1, opt.color_iters)));
    Tensorf Ps, ys;
    for (long it = 0; it < opt.color_iters; ++it) {
      Stream r(opt.seed, 2, std::uint64_t(it));
      color_batch(scene, opt, r, P, D, C);
      sdf_batch(scene, opt, r, Ps, ys);
      adam.zero_grad();
      const Tensorf normals = model.sdf_infer(P, true, false).gradient;
      const SdfOutput so = model.sdf_forward(constant(P), false);
      const Var<float> c = model.color_forward(constant(P), constant(normals), constant(D), so.feature);
      const Var<float> Lc = mean(abs(sub(c, constant(C))));
      const Var<float> Ls = mean(abs(sub(model.sdf_forward(constant(Ps), false, false).sdf, constant(ys))));
      const Var<float> L = add(Lc, Ls);
      if (!std::isfinite(L.item())) throw Error("fit_scene: the colour loss became NaN or Inf at iteration " + std::to_string(it));
      backward(L);
      adam.step();
      if (progress) progress({"colour", it + 1, opt.color_iters, Lc.item()});
    }
  }
  model.variance().node->value(0, 0) = std::log(opt.inv_s) / 10.f;
  // 3. errors on fresh points.
  FitSceneReport rep;
  {
    FitSceneOptions big = opt;
    big.sdf_batch = big.color_batch = 16384;
    Stream r(opt.seed, 3, 0);
    sdf_batch(scene, big, r, P, y);
    const Tensorf f = model.sdf_infer(P, false, false).sdf;
    const Index n_near = big.sdf_batch * 3 / 4;
    rep.sdf_mae_near = double((f.topRows(n_near) - y.topRows(n_near)).cwiseAbs().mean());
    rep.sdf_mae_uniform = double((f.bottomRows(P.rows() - n_near) - y.bottomRows(P.rows() - n_near)).cwiseAbs().mean());
    color_batch(scene, big, r, P, D, C);
    const SdfValues sv = model.sdf_infer(P, true, true);
    const Tensorf c = model.color_infer(P, sv.gradient, D, sv.feature);
    rep.color_mae = double((c - C).cwiseAbs().mean());
  }
  return rep;
}

}  // namespace mneu::optim
