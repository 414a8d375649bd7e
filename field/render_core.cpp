// field/render_core.cpp: the taped forms of render_core.hpp's equations (the plain ones are inline).
#include <mneu/field/render_core.hpp>

#include <mneu/autodiff/ops.hpp>

namespace mneu::neus {

using namespace ad;

Var<float> sample_alpha(const Var<float>& f, const Var<float>& true_cos, const Tensorf& half_dist,
                        const Var<float>& inv_s, float a) {
  const Var<float> ic = neg(add(scale(relu(add_scalar(scale(true_cos, -0.5f), 0.5f)), 1.f - a), scale(relu(neg(true_cos)), a)));
  const Var<float> hd = mul(ic, constant(half_dist));
  const Var<float> p = sigmoid(mul(sub(f, hd), inv_s)), n = sigmoid(mul(add(f, hd), inv_s));
  return clamp(div(add_scalar(sub(p, n), kAlphaGuard), add_scalar(p, kAlphaGuard)), 0.f, 1.f);
}

Var<float> background_alpha(const Var<float>& raw, const Tensorf& dist) {
  return add_scalar(neg(exp(neg(mul(softplus(raw, 1.f, 20.f), constant(dist))))), 1.f);
}

Var<float> weights(const Var<float>& alpha) {
  return mul(alpha, cumprod_excl_cols(add_scalar(neg(alpha), 1.f + kTransGuard)));
}

Var<float> select(const Tensorf& sel, const Var<float>& a, const Var<float>& b) {
  return add(mul(a, constant(sel)), mul(b, constant(Tensorf((1.f - sel.array()).matrix()))));
}

}  // namespace mneu::neus
