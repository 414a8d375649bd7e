// tests/field/test_sampler.cpp: the fast sampler against the exact one (field/render.hpp Sampler), its
// surface bound (field/surface_bound.hpp), and the render core's taped forms against the plain ones
// (field/render_core.hpp).
//
// Models: the fixture checkpoint (tests/data/neus: a perturbed NeuS with a background NeRF; its own
// variance gives a soft field, inv_s 22, and raised to inv_s 2000 a sharp one), the demo's trained small
// model (no background), and the reference architecture at its geometric initialisation.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <random>
#include <vector>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/frozen_density.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/field/render_core.hpp>
#include <mneu/field/surface_bound.hpp>
#include "neus_fixture.hpp"

namespace test_sampler {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Index;

namespace {

using neus_fixture::fixture;
using neus_fixture::scene_small;

// Camera rays of a small view (many miss the object, some graze it) plus rays through the centre.
Tensorf test_rays(int size) {
  const RayBatch a = camera_rays(look_at({1.9, -1.2, 1.1}, {0, 0, 0}, {0, 0, 1}, size, size, 0.9));
  const RayBatch b = camera_rays(look_at({-0.6, 2.2, -0.9}, {0.05, 0, 0.05}, {0, 0, 1}, size, size, 0.5));
  Tensorf r(a.rows() + b.rows(), 6);
  r.topRows(a.rows()) = a;
  r.bottomRows(b.rows()) = b;
  return r;
}

RenderOptions small_opts(Sampler s) {
  RenderOptions ro;
  ro.sampler = s;
  ro.bound.resolution = 32;  // a coarse bound: fast to build, and a looser one tests the walk harder
  return ro;
}

struct Pair {
  RenderResult exact, fast;
};

Pair render_both(const NeusModel& m, const Tensorf& rays, RenderOptions ro = small_opts(Sampler::exact)) {
  Pair p;
  ro.sampler = Sampler::exact;
  p.exact = render_rays(m, rays, ro);
  ro.sampler = Sampler::fast;
  p.fast = render_rays(m, rays, ro);
  return p;
}

// PSNR of colours a against b (values in [0, 1]); identical colours give 300 dB.
double psnr_db(const Tensorf& a, const Tensorf& b) {
  const double mse = (a - b).squaredNorm() / double(a.size());
  return 10 * std::log10(1.0 / std::max(mse, 1e-30));
}

// Per ray: |fast - exact| colour <= the fast render's dropped weight (colours lie in [0, 1]) plus the
// last bits the network's batches differ in; weight sum and depth agree up to the transmittance a
// terminated ray left (at most the termination threshold) and rounding.
void check_within_dropped(const Pair& p, float termination, float far) {
  const Index n = p.exact.rgb.rows();
  int worst = 0;
  double worst_excess = -1;
  for (Index r = 0; r < n; ++r) {
    const float d = p.fast.dropped(r, 0);
    const float e = (p.fast.rgb.row(r) - p.exact.rgb.row(r)).cwiseAbs().maxCoeff();
    const double excess = double(e) - double(d);
    if (excess > worst_excess) {
      worst_excess = excess;
      worst = int(r);
    }
    CHECK(e <= d + 2e-4f);
    CHECK(std::abs(p.fast.weight_sum(r, 0) - p.exact.weight_sum(r, 0)) <= termination + 2e-4f);
    CHECK(std::abs(p.fast.depth(r, 0) - p.exact.depth(r, 0)) <= termination * far + 2e-3f);
  }
  MESSAGE("largest colour error above the dropped weight: " << worst_excess << " (ray " << worst << ")");
}

// The models the render comparisons run on: a soft and a sharp field with a background NeRF, and a
// trained one without.
struct Case {
  const char* name;
  NeusModel model;
};
std::vector<Case> sampler_cases() {
  std::vector<Case> c;
  c.push_back({"fixture soft (inv_s 22, background NeRF)", fixture()});
  c.push_back({"fixture sharp (inv_s 2000, background NeRF)", fixture(2000)});
  c.push_back({"scene_small (trained, no background)", scene_small()});
  return c;
}

}  // namespace

TEST_CASE("an interval the bound proves empty has exactly the empty alpha, for any sdf and gradient the bound allows") {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  int proved = 0;
  for (int i = 0; i < 200000; ++i) {
    const float inv_s = std::exp(u(rng) * 9.f), dist = 1e-4f + u(rng) * 0.1f, cos_max = u(rng) * 3.f;
    const float lo = (u(rng) * 40.f - 5.f) / inv_s, a = i % 3 == 0 ? 1.f : u(rng);
    if (!neus::sample_alpha_empty(lo, cos_max, dist, inv_s, a)) continue;
    ++proved;
    // Any sdf >= lo and any true cosine within +-cos_max, at the same anneal ratio; and the extremes.
    const float f = lo + u(rng) * u(rng) * 2.f, tc = (u(rng) * 2.f - 1.f) * cos_max;
    REQUIRE(neus::sample_alpha(f, tc, dist, inv_s, a) == neus::empty_alpha());
    for (float c : {-cos_max, 0.f, cos_max}) REQUIRE(neus::sample_alpha(lo, c, dist, inv_s, a) == neus::empty_alpha());
  }
  MESSAGE(proved << " intervals proved empty");
  CHECK(proved > 10000);
}

TEST_CASE("the surface bound holds at random points and near the surface of three models") {
  for (int which = 0; which < 3; ++which) {
    CAPTURE(which);
    const NeusModel m = which == 0 ? fixture() : which == 1 ? scene_small() : NeusModel(ModelConfig::neus(), 3);
    const SurfaceBound b(m);  // the default grid
    std::mt19937 rng(7);
    std::uniform_real_distribution<float> u(-1.6f, 1.6f);
    Tensorf P(20000, 3);
    for (Index i = 0; i < P.rows(); ++i) P.row(i) << u(rng), u(rng), u(rng);
    const Tensorf f = m.sdf_infer(P, false, false).sdf;
    int inside = 0, violations = 0;
    double slack = 0, worst = 0;
    for (Index i = 0; i < P.rows(); ++i) {
      float lo, hi, L;
      if (!b.bounds(P.row(i).transpose(), &lo, &hi, &L)) continue;
      ++inside;
      if (!(lo <= f(i, 0) && f(i, 0) <= hi)) {
        ++violations;
        worst = std::max(worst, double(std::max(lo - f(i, 0), f(i, 0) - hi)));
      }
      slack += double(hi - lo);
    }
    MESSAGE("model " << which << ": " << inside << " points in the grid, mean bound width " << slack / inside
                      << "; " << violations << " outside the bound, by at most " << worst);
    CHECK(inside > 15000);
    CHECK(violations == 0);
  }
}

TEST_CASE("the grid's interpolation is the network at its nodes and trilinear between them") {
  const NeusModel m = fixture();
  SurfaceBoundOptions bo;
  bo.resolution = 9;  // nodes at -1.5 + 0.375 k
  const SurfaceBound b(m, bo);
  Tensorf P(3, 3);
  P << -0.375f, 0.75f, 0.f, 0.375f, -1.125f, 1.5f, -1.5f, 0.f, 0.375f;
  const Tensorf f = m.sdf_infer(P, false, false).sdf;
  for (Index i = 0; i < P.rows(); ++i) CHECK(b.interpolate(P.row(i).transpose()) == doctest::Approx(f(i, 0)).epsilon(1e-6));
  // Along an edge between two nodes the interpolation is linear in the parameter.
  const Eigen::Vector3f a(-0.375f, 0.75f, 0.f), c(0.f, 0.75f, 0.f);
  const float fa = b.interpolate(a), fc = b.interpolate(c);
  for (float t : {0.25f, 0.5f, 0.9f}) CHECK(b.interpolate(a + t * (c - a)) == doctest::Approx(fa + t * (fc - fa)).epsilon(1e-5));
  CHECK(std::isnan(b.interpolate(Eigen::Vector3f(1.6f, 0.f, 0.f))));
}

TEST_CASE("with grid_placement off, the fast sampler places the exact sampler's samples") {
  const NeusModel m = fixture(2000);
  const Tensorf rays = test_rays(12);
  RenderOptions ro = small_opts(Sampler::exact);
  ro.grid_placement = false;
  const RaySamples e = place_samples(m, rays, ro, 0, 0);
  ro.sampler = Sampler::fast;
  const RaySamples f = place_samples(m, rays, ro, 0, 0);
  REQUIRE(e.z.rows() == f.z.rows());
  REQUIRE(e.z.cols() == f.z.cols());
  Index same = 0;
  float worst = 0;
  for (Index r = 0; r < e.z.rows(); ++r) {
    same += std::memcmp(e.z.row(r).data(), f.z.row(r).data(), sizeof(float) * std::size_t(e.z.cols())) == 0;
    worst = std::max(worst, (e.z.row(r) - f.z.row(r)).cwiseAbs().maxCoeff());
  }
  MESSAGE(same << " of " << e.z.rows() << " rays bit-identical; largest distance difference " << worst << "; SDF evaluations "
               << f.evaluated << " fast, " << e.evaluated << " exact");
  // The network's float results depend in their last bits on the batch they are computed in, and the
  // fast sampler's batches are subsets: distances may differ in the last bits, never by more.
  CHECK(worst <= 1e-4f);
  CHECK(f.evaluated < e.evaluated);
}

// RenderOptions::fast_importance (32; NeuS: 64): the grid's placement gives a ray that many up-sampled
// samples where that leaves its render on the grid's values within fast_check and it grazes no surface
// the grid leaves open, NeuS's count elsewhere: fewer samples where the weight is concentrated, so
// fewer evaluations in every later step. One part with NeuS's count when it is 0, with NeuS's distances
// (grid placement off) or the exact sampler; a count the up-sampling steps do not divide is an error,
// not a silently different placement.
TEST_CASE("fast_importance up-samples fewer samples on the rays whose grid render they keep; NeuS's count elsewhere") {
  const NeusModel m = fixture(2000);
  const Tensorf rays = test_rays(8);
  const RenderOptions d;
  REQUIRE(d.fast_importance > 0);
  REQUIRE(d.fast_importance < d.n_importance);
  const int fewer = d.fast_importance;
  const auto bound = cached_bound(m, small_opts(Sampler::fast).bound);
  auto parts_of = [&](const RenderOptions& o, const SurfaceBound* b) { return sampling::place_parts(m, rays, o, 0, b, 0, 0); };
  // Every ray in exactly one part; returns the rays that got the fewer samples.
  auto check_partition = [&](const std::vector<sampling::PlacedPart>& parts, int few) {
    std::vector<int> seen(std::size_t(rays.rows()), 0);
    Index with_few = 0;
    for (const auto& p : parts) {
      REQUIRE(p.rs.z.rows() == Index(p.rows.size()));
      const Index cols = p.rs.z.cols();
      CHECK((cols == d.n_samples + few || cols == d.n_samples + d.n_importance));
      for (Index r : p.rows) ++seen[std::size_t(r)];
      if (cols == d.n_samples + few) with_few += Index(p.rows.size());
    }
    for (int n : seen) CHECK(n == 1);
    return with_few;
  };
  RenderOptions ro = small_opts(Sampler::fast);
  ro.fast_importance = fewer;
  const Index few = check_partition(parts_of(ro, bound.get()), fewer);
  MESSAGE(few << " of " << rays.rows() << " rays up-sampled " << fewer << " samples (sharp fixture)");
  CHECK(few > rays.rows() / 2);  // a sharp field met mostly head-on
  ro.fast_check = 0.f;           // only a ray whose grid render is unchanged to the bit
  CHECK(check_partition(parts_of(ro, bound.get()), fewer) < few);
  ro.fast_check = 1e9f;          // no check: every ray the fewer samples, one part
  CHECK(parts_of(ro, bound.get()).size() == 1);
  CHECK(check_partition(parts_of(ro, bound.get()), fewer) == rays.rows());
  {  // a soft field: its weight is spread, so fewer rays take the fewer samples
    const NeusModel soft = fixture();
    RenderOptions so = small_opts(Sampler::fast);
    so.fast_importance = fewer;
    const auto sb = cached_bound(soft, so.bound);
    const auto parts = sampling::place_parts(soft, rays, so, 0, sb.get(), 0, 0);
    Index n = 0;
    for (const auto& p : parts) n += p.rs.z.cols() == d.n_samples + fewer ? Index(p.rows.size()) : 0;
    MESSAGE(n << " of " << rays.rows() << " rays up-sampled " << fewer << " samples (soft fixture)");
    CHECK(n < few);
  }
  for (int variant = 0; variant < 3; ++variant) {
    CAPTURE(variant);
    RenderOptions o = small_opts(Sampler::fast);
    if (variant == 0) o.fast_importance = 0;  // NeuS's count on the grid, and the unsettled rays on the network
    if (variant == 1) o.grid_placement = false;
    const auto parts = parts_of(o, variant == 2 ? nullptr : bound.get());  // 2: no bound (the exact sampler's)
    REQUIRE(parts.size() == 1);
    CHECK(parts[0].rs.z.cols() == d.n_samples + d.n_importance);
    CHECK(check_partition(parts, fewer) == 0);
    if (variant == 0) CHECK(parts[0].network_rows > 0);
    else CHECK(parts[0].network_rows == 0);
  }
  // The rays the grid does not settle (a graze, a thin part) are placed as with grid_placement off: the
  // exact sampler's distances, up to the last bits of the network's batches.
  {
    RenderOptions net = small_opts(Sampler::fast);
    net.grid_placement = false;
    const RaySamples ref = sampling::place(m, rays, net, 0, bound.get(), 0, 0);
    Index unsettled = 0;
    float worst = 0;
    for (const auto& p : parts_of(small_opts(Sampler::fast), bound.get())) {
      const Index n = Index(p.rows.size());
      for (Index i = n - p.network_rows; i < n; ++i)
        worst = std::max(worst, (p.rs.z.row(i) - ref.z.row(p.rows[std::size_t(i)])).cwiseAbs().maxCoeff());
      unsettled += p.network_rows;
    }
    MESSAGE(unsettled << " of " << rays.rows() << " rays placed on the network's values (sharp fixture)");
    CHECK(unsettled > 0);
    CHECK(unsettled < rays.rows() / 2);
    CHECK(worst <= 1e-4f);
  }
  ro = small_opts(Sampler::fast);
  ro.fast_importance = 30;
  CHECK_THROWS_WITH_AS(parts_of(ro, bound.get()), doctest::Contains("not a multiple of the 4 up-sampling steps"), Error);
  {  // no rays: one empty part
    const auto empty = sampling::place_parts(m, Tensorf(0, 6), small_opts(Sampler::fast), 0, bound.get(), 0, 0);
    REQUIRE(empty.size() == 1);
    CHECK(empty[0].rows.empty());
    CHECK(empty[0].rs.z.rows() == 0);
  }
  // Fewer samples, fewer network evaluations, and the render within the accuracy bound on these rays.
  RenderOptions neus_count = small_opts(Sampler::fast);
  neus_count.fast_importance = 0;
  const RenderResult a = render_rays(m, rays, small_opts(Sampler::fast)), b = render_rays(m, rays, neus_count),
                     e = render_rays(m, rays, small_opts(Sampler::exact));
  MESSAGE("SDF evaluations per ray: " << double(a.stats.placement_sdf + a.stats.shading_sdf) / rays.rows() << " with "
          << fewer << ", " << double(b.stats.placement_sdf + b.stats.shading_sdf) / rays.rows() << " with " << d.n_importance
          << " on every ray; PSNR against exact " << psnr_db(a.rgb, e.rgb) << " / " << psnr_db(b.rgb, e.rgb) << " dB");
  CHECK(a.stats.placement_sdf + a.stats.shading_sdf < b.stats.placement_sdf + b.stats.shading_sdf);
  CHECK(psnr_db(a.rgb, e.rgb) >= 45);
  // A chunk's parts are composited back in ray order: each ray renders as it does alone (its part
  // depends on that ray only), up to the last bits of the network's batches (which move the distances of
  // a ray placed on the network's values, and so its depth, by up to about 1e-4 on this soft field).
  {
    RenderOptions soft_fewer = small_opts(Sampler::fast);
    soft_fewer.fast_importance = fewer;
    const NeusModel soft = fixture();  // both parts present (above)
    const RenderResult all = render_rays(soft, rays, soft_fewer);
    for (Index r = 0; r < rays.rows(); ++r) {
      CAPTURE(r);
      const RenderResult one = render_rays(soft, rays.middleRows(r, 1), soft_fewer);
      CHECK((one.rgb.row(0) - all.rgb.row(r)).cwiseAbs().maxCoeff() <= 1e-5f);
      CHECK(std::abs(one.depth(0, 0) - all.depth(r, 0)) <= 5e-4f);
      CHECK(std::abs(one.weight_sum(0, 0) - all.weight_sum(r, 0)) <= 1e-5f);
    }
  }
}

TEST_CASE("with NeuS's sample distances, fast renders equal exact ones within each ray's dropped weight: soft, sharp, no background") {
  std::vector<Case> cases = sampler_cases();
  const Tensorf rays = test_rays(16);
  RenderOptions ro = small_opts(Sampler::exact);
  ro.grid_placement = false;
  for (Case& c : cases) {
    const std::string name = c.name;
    CAPTURE(name);
    const Pair p = render_both(c.model, rays, ro);
    MESSAGE(name << ": SDF evaluations per ray fast " << double(p.fast.stats.placement_sdf + p.fast.stats.shading_sdf) / rays.rows()
                   << " exact " << double(p.exact.stats.placement_sdf + p.exact.stats.shading_sdf) / rays.rows()
                   << "; colour " << double(p.fast.stats.colour) / rays.rows() << " vs " << double(p.exact.stats.colour) / rays.rows()
                   << "; max dropped " << p.fast.stats.max_dropped);
    CHECK(p.exact.stats.max_dropped == 0);
    CHECK(p.exact.dropped.maxCoeff() == 0);
    check_within_dropped(p, RenderOptions{}.termination, 100.f);
    CHECK(p.fast.stats.shading_sdf < p.exact.stats.shading_sdf);
    CHECK(p.fast.stats.colour < p.exact.stats.colour);
  }
}

// The samples the fast sampler leaves without a colour of its own (provably empty ones, the lightest
// ones past the budget) take the colour of their nearest coloured neighbour along the ray. Left black,
// the colour error of a ray would be about its dropped weight times the colour those samples have (about
// 0.5 for the fixtures' networks); with the neighbour's colour it is a small part of it. With NeuS's
// sample distances the dropped weight is the fixtures' only colour error that large (the trained model's
// interpolated alphas add their own, which the other tests bound).
TEST_CASE("a fast render's samples without a colour of their own take their neighbour's: the colour error is a small part of the dropped weight") {
  const Tensorf rays = test_rays(16);
  RenderOptions ro = small_opts(Sampler::exact);
  ro.grid_placement = false;
  for (const float inv_s : {0.f, 2000.f}) {
    CAPTURE(inv_s);
    const Pair p = render_both(fixture(inv_s), rays, ro);  // 0: the fixture's own (22)
    double error = 0, dropped = 0;
    for (Index r = 0; r < rays.rows(); ++r) {
      error += (p.fast.rgb.row(r) - p.exact.rgb.row(r)).cwiseAbs().sum() / 3.0;
      dropped += p.fast.dropped(r, 0);
    }
    MESSAGE("mean colour error " << error / double(rays.rows()) << ", mean dropped weight " << dropped / double(rays.rows()));
    CHECK(dropped > 0);  // something was left without a colour of its own
    CHECK(error <= 0.1 * dropped);
  }
}

TEST_CASE("grid placement renders like the exact sampler: PSNR >= 45 dB, every ray's depth within the depth test's tolerance") {
  std::vector<Case> cases = sampler_cases();
  const Tensorf rays = test_rays(16);
  for (const int fewer : {0, 32}) {  // NeuS's count, and fewer where the grid allows (RenderOptions::fast_importance)
    for (Case& c : cases) {
      const std::string name = c.name;
      CAPTURE(name);
      RenderOptions ro;  // the default grid (64^3): the interpolation the samples are placed on
      ro.fast_importance = fewer;
      CAPTURE(fewer);
      const Pair p = render_both(c.model, rays, ro);
      const double psnr = psnr_db(p.fast.rgb, p.exact.rgb);
      const float worst_rgb = (p.fast.rgb - p.exact.rgb).cwiseAbs().maxCoeff();
      const float worst_ws = (p.fast.weight_sum - p.exact.weight_sum).cwiseAbs().maxCoeff();
      const float worst_depth = (p.fast.depth - p.exact.depth).cwiseAbs().maxCoeff();
      MESSAGE(name << ": PSNR " << psnr << " dB; largest per-ray difference: colour " << worst_rgb << ", weight sum "
                   << worst_ws << ", depth " << worst_depth << "; placement SDF per ray " << double(p.fast.stats.placement_sdf) / rays.rows()
                   << " vs " << double(p.exact.stats.placement_sdf) / rays.rows());
      CHECK(psnr >= 45);
      CHECK(worst_rgb <= 0.05f);
      CHECK(worst_ws <= 0.05f);
      CHECK(worst_depth <= 0.2f);
      CHECK(p.fast.stats.placement_sdf < p.exact.stats.placement_sdf);
    }
  }
}

// Orbit views of the demo's trained model with the object filling the frame: rays that graze a part or
// pass a thin one the 64^3 grid rounds off (its SDF's minimum along the ray positive on the grid, below
// zero in the network) are placed on the network's values (RenderStats::network_placed); placed on the
// grid they lost the part (the worst view was 40.9 dB, one ray 0.27 in colour and 0.85 in depth).
TEST_CASE("every orbit view of the trained model with the object filling the frame renders within 45 dB of exact") {
  const NeusModel m = scene_small();
  const std::vector<Camera> cams = orbit_cameras(8, 2.5, 30, 32, 32, 0.45);
  const Index per = 32 * 32;
  Tensorf rays(per * Index(cams.size()), 6);
  for (std::size_t v = 0; v < cams.size(); ++v) rays.middleRows(Index(v) * per, per) = camera_rays(cams[v]);
  RenderOptions ex;
  ex.sampler = Sampler::exact;
  const RenderResult e = render_rays(m, rays, ex);
  for (const int fewer : {0, 32}) {
    CAPTURE(fewer);
    RenderOptions ro;  // the default bound
    ro.fast_importance = fewer;
    const RenderResult f = render_rays(m, rays, ro);
    double worst = 1e9;
    for (std::size_t v = 0; v < cams.size(); ++v)
      worst = std::min(worst, psnr_db(f.rgb.middleRows(Index(v) * per, per), e.rgb.middleRows(Index(v) * per, per)));
    const float worst_rgb = (f.rgb - e.rgb).cwiseAbs().maxCoeff();
    MESSAGE("worst view " << worst << " dB, largest per-ray colour difference " << worst_rgb << "; "
                          << f.stats.network_placed << " of " << rays.rows() << " rays placed on the network's values");
    CHECK(worst >= 45);
    CHECK(worst_rgb <= 0.1f);
    CHECK(f.stats.network_placed > 0);
    CHECK(f.stats.network_placed < rays.rows() / 5);
  }
}

TEST_CASE("the fast sampler is bit-identical with 1 and 2 threads") {
  const NeusModel m = fixture(2000);
  const Tensorf rays = test_rays(12);
  for (const int fewer : {0, 32}) {  // NeuS's count, and fewer where the grid allows (two parts a chunk)
    CAPTURE(fewer);
    RenderOptions ro = small_opts(Sampler::fast);
    ro.fast_importance = fewer;
    RenderResult r[2];
    for (int t = 0; t < 2; ++t) {
      ThreadScope s(t + 1);
      r[t] = render_rays(m, rays, ro);
    }
    auto same = [](const Tensorf& a, const Tensorf& b) {
      return std::memcmp(a.data(), b.data(), sizeof(float) * std::size_t(a.size())) == 0;
    };
    CHECK(same(r[0].rgb, r[1].rgb));
    CHECK(same(r[0].depth, r[1].depth));
    CHECK(same(r[0].normal, r[1].normal));
    CHECK(same(r[0].dropped, r[1].dropped));
  }
}

TEST_CASE("with NeuS's sample distances, the frozen-density cache keeps the same samples with the fast sampler as with the exact one") {
  const NeusModel m = fixture(2000);
  const Tensorf rays = test_rays(12);
  RenderOptions fast = small_opts(Sampler::fast);
  fast.grid_placement = false;
  const FrozenRays e = freeze_rays(m, rays, small_opts(Sampler::exact), 1e-4f);
  const FrozenRays f = freeze_rays(m, rays, fast, 1e-4f);
  REQUIRE(e.n_rays == f.n_rays);
  Index differ = 0;
  for (Index r = 0; r < e.n_rays; ++r)
    differ += (e.offset[std::size_t(r) + 1] - e.offset[std::size_t(r)]) != (f.offset[std::size_t(r) + 1] - f.offset[std::size_t(r)]);
  MESSAGE("kept " << f.kept() << " fast, " << e.kept() << " exact; rays whose count differs " << differ);
  CHECK(differ <= e.n_rays / 100);
  const Tensorf ce = frozen_colour_infer(m, e), cf = frozen_colour_infer(m, f);
  CHECK((ce - cf).cwiseAbs().maxCoeff() <= 1e-3f);
  CHECK(f.total_samples == e.total_samples);
}

// The colour edit's cache with the default fast sampler (grid placement): its cached colours are the
// colours the colour network is trained through, so they must be those of the exact cache to the
// rendering's accuracy (PSNR >= 45 dB, every ray within 0.05; weight sums within 0.05, depths within
// the depth test's 0.2), on a soft and a sharp field and one without background.
TEST_CASE("with grid placement, the frozen-density cache's colours are the exact cache's: PSNR >= 45 dB, every ray within 0.05") {
  std::vector<Case> cases = sampler_cases();
  const Tensorf rays = test_rays(12);
  for (const int fewer : {0, 32}) {  // NeuS's count, and fewer where the grid allows (RenderOptions::fast_importance)
    for (Case& c : cases) {
      const std::string name = c.name;
      CAPTURE(name);
      RenderOptions ro;  // the default grid (64^3), as the colour edit uses it
      ro.fast_importance = fewer;
      CAPTURE(fewer);
      ro.sampler = Sampler::exact;
      const FrozenRays e = freeze_rays(c.model, rays, ro, 1e-4f);
      ro.sampler = Sampler::fast;
      Index kept_min_weight = 0;
      // min_weight alone, then with a budget of 1e-3 (optim::ColourEditOptions::cache_budget's default),
      // which keeps fewer samples.
      for (float budget : {0.f, 1e-3f}) {
        CAPTURE(budget);
        const FrozenRays f = freeze_rays(c.model, rays, ro, 1e-4f, budget);
        REQUIRE(f.n_rays == e.n_rays);
        const Tensorf ce = frozen_colour_infer(c.model, e), cf = frozen_colour_infer(c.model, f);
        const double psnr = psnr_db(cf, ce);
        const float worst = (ce - cf).cwiseAbs().maxCoeff();
        MESSAGE(name << ", budget " << budget << ": cached colours fast vs exact PSNR " << psnr << " dB, worst ray "
                     << worst << "; kept samples " << f.kept() << " vs " << e.kept()
                     << ", weight sums differ by at most " << (f.weight_sum - e.weight_sum).cwiseAbs().maxCoeff());
        CHECK(psnr >= 45);
        CHECK(worst <= 0.05f);
        CHECK((f.weight_sum - e.weight_sum).cwiseAbs().maxCoeff() <= 0.05f);
        CHECK((f.depth - e.depth).cwiseAbs().maxCoeff() <= 0.2f);
        if (budget == 0.f) kept_min_weight = f.kept();
        else CHECK(f.kept() < kept_min_weight);
      }
    }
  }
}

TEST_CASE("the taped render core equals the plain one") {
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  const Index K = 4000;
  Tensorf f(K, 1), tc(K, 1), hd(K, 1), raw(K, 1), dist(K, 1);
  for (Index i = 0; i < K; ++i) {
    f(i, 0) = 0.05f * u(rng);
    tc(i, 0) = u(rng);
    dist(i, 0) = 0.001f + 0.03f * (u(rng) + 1.f);
    hd(i, 0) = dist(i, 0) * 0.5f;
    raw(i, 0) = 5.f * u(rng);
  }
  for (float a : {0.f, 0.3f, 1.f}) {
    const float inv_s = 300.f;
    const Tensorf taped = neus::sample_alpha(ad::constant(f), ad::constant(tc), hd, ad::constant(Tensorf(Tensorf::Constant(1, 1, inv_s))), a).value();
    for (Index i = 0; i < K; ++i) CHECK(std::abs(taped(i, 0) - neus::sample_alpha(f(i, 0), tc(i, 0), dist(i, 0), inv_s, a)) <= 2e-6f);
  }
  const Tensorf tb = neus::background_alpha(ad::constant(raw), dist).value();
  for (Index i = 0; i < K; ++i) CHECK(std::abs(tb(i, 0) - neus::background_alpha(raw(i, 0), dist(i, 0))) <= 1e-6f);
  // Weights of 40 rays of 100 samples: the taped exclusive cumprod against the plain transmittance.
  Tensorf alpha(40, 100);
  for (Index i = 0; i < alpha.size(); ++i) alpha.data()[i] = 0.5f * (u(rng) + 1.f) * (u(rng) > 0.8f ? 1.f : 0.02f);
  const Tensorf w = neus::weights(ad::constant(alpha)).value();
  for (Index r = 0; r < alpha.rows(); ++r) {
    float T = 1.f;
    for (Index k = 0; k < alpha.cols(); ++k) {
      CHECK(std::abs(w(r, k) - alpha(r, k) * T) <= 1e-6f);
      T = neus::transmit(T, alpha(r, k));
    }
  }
}

}  // namespace test_sampler

