// field/surface_bound.cpp: the grid bound of surface_bound.hpp and the model's cache of it.
#include <mneu/field/surface_bound.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>

#include <mneu/core/error.hpp>
#include <mneu/field/model.hpp>

namespace mneu {

using Eigen::Index;

SurfaceBound::SurfaceBound(const NeusModel& model, const SurfaceBoundOptions& opt) : opt_(opt) {
  if (opt.resolution < 2 || opt.resolution > 1024) throw Error("surface bound: resolution must be in [2, 1024]");
  if (!(opt.extent > 0) || !(opt.margin >= 1) || !(opt.floor >= 0))
    throw Error("surface bound: extent must be > 0, margin >= 1 and floor >= 0");
  const auto t0 = std::chrono::steady_clock::now();
  n_ = opt.resolution;
  h_ = 2.f * opt.extent / float(n_ - 1);
  const Index N = Index(n_) * n_ * n_;
  Tensorf P(N, 3);
  for (int i = 0; i < n_; ++i)
    for (int j = 0; j < n_; ++j)
      for (int k = 0; k < n_; ++k) {
        const Index r = Index(node(i, j, k));
        P(r, 0) = -opt.extent + h_ * float(i);
        P(r, 1) = -opt.extent + h_ * float(j);
        P(r, 2) = -opt.extent + h_ * float(k);
      }
  const SdfValues sv = model.sdf_infer(P, true, false);
  values_.resize(std::size_t(N));
  std::vector<float> gnorm(static_cast<std::size_t>(N));
  for (Index r = 0; r < N; ++r) {
    values_[std::size_t(r)] = sv.sdf(r, 0);
    gnorm[std::size_t(r)] = sv.gradient.row(r).norm();
  }
  // Largest gradient norm over each node's 3 x 3 x 3 neighbourhood, then over each cell's 8 corners:
  // the cell's and its 26 neighbours' nodes.
  auto widen = [&](const std::vector<float>& in, int axis) {
    std::vector<float> out(in.size());
    for (int i = 0; i < n_; ++i)
      for (int j = 0; j < n_; ++j)
        for (int k = 0; k < n_; ++k) {
          int c[3] = {i, j, k};
          float m = in[node(i, j, k)];
          for (int s : {-1, 1}) {
            int d[3] = {c[0], c[1], c[2]};
            d[axis] = std::clamp(c[axis] + s, 0, n_ - 1);
            m = std::max(m, in[node(d[0], d[1], d[2])]);
          }
          out[node(i, j, k)] = m;
        }
    return out;
  };
  for (int axis = 0; axis < 3; ++axis) gnorm = widen(gnorm, axis);
  const int m = n_ - 1;
  cell_lip_.resize(std::size_t(m) * m * m);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < m; ++j)
      for (int k = 0; k < m; ++k) {
        float g = 0;
        for (int c = 0; c < 8; ++c) g = std::max(g, gnorm[node(i + (c & 1), j + ((c >> 1) & 1), k + (c >> 2))]);
        // A non-finite gradient anywhere near makes the cell unbounded (never skipped).
        cell_lip_[(std::size_t(i) * m + std::size_t(j)) * m + std::size_t(k)] =
            std::isfinite(g) ? opt.margin * g + opt.floor : std::numeric_limits<float>::infinity();
      }
  for (float& v : values_)
    if (!std::isfinite(v)) v = std::numeric_limits<float>::quiet_NaN();
  seconds_ = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

bool SurfaceBound::cell_of(const Eigen::Vector3f& p, int c[3]) const {
  for (int a = 0; a < 3; ++a) {
    const float u = (p[a] + opt_.extent) / h_;
    if (!(u >= 0.f) || !(u <= float(n_ - 1))) return false;
    c[a] = std::min(int(u), n_ - 2);
  }
  return true;
}

float SurfaceBound::lipschitz(const Eigen::Vector3f& p) const {
  int c[3];
  if (!cell_of(p, c)) return std::numeric_limits<float>::infinity();
  const int m = n_ - 1;
  return cell_lip_[(std::size_t(c[0]) * m + std::size_t(c[1])) * m + std::size_t(c[2])];
}

bool SurfaceBound::bounds(const Eigen::Vector3f& p, float* lo, float* hi, float* lipschitz_out) const {
  constexpr float inf = std::numeric_limits<float>::infinity();
  int c[3];
  if (!cell_of(p, c)) {
    *lo = -inf;
    *hi = inf;
    if (lipschitz_out) *lipschitz_out = inf;
    return false;
  }
  const float L = lipschitz(p);
  float l = -inf, u = inf;
  for (int q = 0; q < 8; ++q) {
    const int i = c[0] + (q & 1), j = c[1] + ((q >> 1) & 1), k = c[2] + (q >> 2);
    const float f = values_[node(i, j, k)];
    const Eigen::Vector3f v(-opt_.extent + h_ * float(i), -opt_.extent + h_ * float(j), -opt_.extent + h_ * float(k));
    const float r = L * (p - v).norm();
    l = std::max(l, f - r);
    u = std::min(u, f + r);
  }
  // NaN corners or an infinite L leave the bound open.
  *lo = std::isnan(l) ? -inf : l;
  *hi = std::isnan(u) ? inf : u;
  if (lipschitz_out) *lipschitz_out = L;
  return std::isfinite(*lo) && std::isfinite(*hi);
}

float SurfaceBound::interpolate(const Eigen::Vector3f& p) const {
  int c[3];
  if (!cell_of(p, c)) return std::numeric_limits<float>::quiet_NaN();
  float t[3];
  for (int a = 0; a < 3; ++a) t[a] = std::clamp((p[a] + opt_.extent) / h_ - float(c[a]), 0.f, 1.f);
  float v = 0;
  for (int q = 0; q < 8; ++q) {
    const int dx = q & 1, dy = (q >> 1) & 1, dz = q >> 2;
    const float w = (dx ? t[0] : 1 - t[0]) * (dy ? t[1] : 1 - t[1]) * (dz ? t[2] : 1 - t[2]);
    v += w * values_[node(c[0] + dx, c[1] + dy, c[2] + dz)];
  }
  return v;
}

namespace {

// FNV-1a over the bytes of every SDF parameter, in registration order.
std::uint64_t sdf_hash(const NeusModel& model) {
  std::uint64_t h = 1469598103934665603ull;
  for (const auto& p : model.group(NeusModel::kSdf)) {
    const Tensorf& v = p.value();
    const auto* b = reinterpret_cast<const unsigned char*>(v.data());
    const std::size_t n = std::size_t(v.size()) * sizeof(float);
    for (std::size_t i = 0; i < n; ++i) h = (h ^ b[i]) * 1099511628211ull;
  }
  return h;
}

bool same(const SurfaceBoundOptions& a, const SurfaceBoundOptions& b) {
  return a.resolution == b.resolution && a.extent == b.extent && a.margin == b.margin && a.floor == b.floor;
}

}  // namespace

std::shared_ptr<const SurfaceBound> cached_bound(const NeusModel& model, const SurfaceBoundOptions& opt) {
  SurfaceBoundCache& c = model.bound_cache();
  const std::uint64_t h = sdf_hash(model);
  std::lock_guard<std::mutex> lock(c.mutex);
  if (!c.bound || c.hash != h || !same(c.options, opt)) {
    c.bound = std::make_shared<const SurfaceBound>(model, opt);
    c.hash = h;
    c.options = opt;
  }
  return c.bound;
}

}  // namespace mneu
