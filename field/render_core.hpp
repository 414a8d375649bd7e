#pragma once
// field/render_core.hpp: NeuS's volume-rendering equations, written once (NEUS.md "Rendering"; the
// reference's renderer.py, up_sample and render_core). Inference (render.cpp), the training render on
// the tape (render.cpp), the sample placement (sampling.cpp) and the frozen-density cache
// (frozen_density.cpp) all call these; tests/field/test_render_core.cpp holds the taped forms to the
// plain ones.
//
// Along a ray, an interval [z_i, z_i + dist_i] whose SDF is estimated as prev at its start and next at
// its end has the discrete opacity (NeuS's eq. 13, with the reference's 1e-5 guards)
//     alpha_i = (Phi(s prev) - Phi(s next) + 1e-5) / (Phi(s prev) + 1e-5),    Phi the sigmoid, s = inv_s,
// and the weights are w_i = alpha_i T_i with the exclusive transmittance T_{i+1} = T_i (1 - alpha_i + 1e-7).
// render_core estimates prev and next from the SDF f at the interval's mid-point and its gradient g:
//     true_cos = d . g,  c = -(relu(-true_cos / 2 + 1/2) (1 - a) + relu(-true_cos) a)   (a: cos-anneal ratio)
//     prev = f - c dist / 2,   next = f + c dist / 2,   alpha clipped to [0, 1];
// up_sample estimates them from the SDF at the interval's two ends (see sampling.hpp).
// Outside the unit sphere (with a background NeRF) alpha and colour come from the background model:
//     alpha = 1 - exp(-softplus(raw) dist)   (PyTorch's softplus: threshold 20).
//
// Empty space: when s next >= 17.5 (hence s prev >= s next, as c <= 0), both sigmoids round to exactly
// 1.0f and alpha is exactly kEmptyAlpha, whatever f and g are. The accelerated sampler (sampling.hpp)
// uses this to skip network evaluations without changing a bit of the result.
#include <algorithm>
#include <cmath>

#include <mneu/autodiff/var.hpp>
#include <mneu/core/tensor.hpp>

namespace mneu::neus {

constexpr float kAlphaGuard = 1e-5f;  // the 1e-5 in alpha's numerator and denominator
constexpr float kTransGuard = 1e-7f;  // the 1e-7 in the transmittance's factor
// sigmoid(x) rounds to exactly 1.0f in float for x >= 16.64 (exp(-x) below half an ulp of 1); 17.5
// leaves room for the rounding of the arguments themselves.
constexpr float kSaturatedArg = 17.5f;

inline float sigmoid(float x) { return 1.f / (1.f + std::exp(-x)); }

// alpha of an interval from the SDF estimates at its ends (not clipped: up_sample's form).
inline float interval_alpha(float prev, float next, float inv_s) {
  const float p = sigmoid(prev * inv_s), n = sigmoid(next * inv_s);
  return (p - n + kAlphaGuard) / (p + kAlphaGuard);
}

// The alpha of an interval in empty space: interval_alpha with both sigmoids exactly 1.
inline float empty_alpha() { return (1.f - 1.f + kAlphaGuard) / (1.f + kAlphaGuard); }

// render_core's iter_cos from true_cos = d . grad and the cos-anneal ratio a.
inline float iter_cos(float true_cos, float a) {
  return -(std::max(-true_cos * 0.5f + 0.5f, 0.f) * (1.f - a) + std::max(-true_cos, 0.f) * a);
}

// render_core's alpha of the interval of length dist around a sample with SDF f and d . grad = true_cos.
inline float sample_alpha(float f, float true_cos, float dist, float inv_s, float a) {
  const float ic = iter_cos(true_cos, a);
  return std::clamp(interval_alpha(f - ic * dist * 0.5f, f + ic * dist * 0.5f, inv_s), 0.f, 1.f);
}

// True when sample_alpha (with cos-anneal ratio a) is exactly empty_alpha() for every SDF value >= f_lo
// and every gradient with |d . grad| <= cos_max: |iter_cos| <= (1 - a) (1 + cos_max) / 2 + a cos_max.
inline bool sample_alpha_empty(float f_lo, float cos_max, float dist, float inv_s, float a) {
  const float ic = (1.f - a) * (1.f + cos_max) * 0.5f + a * cos_max;
  return (f_lo - ic * dist * 0.5f) * inv_s >= kSaturatedArg;
}

// PyTorch's F.softplus (beta 1, threshold 20) of the background's raw density, then its alpha.
inline float background_alpha(float raw, float dist) {
  const float density = raw > 20.f ? raw : std::log1p(std::exp(raw));
  return 1.f - std::exp(-density * dist);
}

// The transmittance after an interval of opacity alpha.
inline float transmit(float T, float alpha) { return T * (1.f - alpha + kTransGuard); }

// ---- the same on the tape (training, taped colour extraction) ----
// f, true_cos: K x 1; half_dist: K x 1 constants (dist / 2); inv_s: 1 x 1. K x 1 alphas in [0, 1].
ad::Var<float> sample_alpha(const ad::Var<float>& f, const ad::Var<float>& true_cos, const Tensorf& half_dist,
                            const ad::Var<float>& inv_s, float a);
// raw: K x 1 background raw densities, dist: K x 1 constants.
ad::Var<float> background_alpha(const ad::Var<float>& raw, const Tensorf& dist);
// alpha: R x S, each row one ray front to back: the weights alpha * exclusive cumprod(1 - alpha + 1e-7).
ad::Var<float> weights(const ad::Var<float>& alpha);
// sel * a + (1 - sel) * b for a constant 0/1 selector of a's shape.
ad::Var<float> select(const Tensorf& sel, const ad::Var<float>& a, const ad::Var<float>& b);

}  // namespace mneu::neus
