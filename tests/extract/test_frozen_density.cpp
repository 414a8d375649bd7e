#include <doctest/doctest.h>

#include <algorithm>
#include <functional>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/field/frozen_density.hpp>
#include <mneu/mesh/mesh.hpp>

namespace test_frozen_density {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;
using Eigen::Index;

namespace {

// The exact sampler: these tests hold the cache to the full renderer and to the taped path, which
// evaluate every sample (tests/field/test_sampler.cpp covers the fast sampler's cache).
RenderOptions small_render() {
  RenderOptions ro;
  ro.sampler = Sampler::exact;
  ro.n_samples = 32;
  ro.n_importance = 32;
  ro.up_sample_steps = 2;
  return ro;
}

Tensorf view_rays(int size) {
  const Camera cam = look_at({0.3, -0.4, 2.4}, {0, 0, 0}, {0, 0, 1}, size, size, 0.9);
  const RayBatch rb = camera_rays(cam);
  return Tensorf(rb);
}

// A sharper density than the geometric init's inv_s = exp(3), as a trained model has.
void sharpen(NeusModel& model, float variance) {
  ad::Var<float> v = model.params().at("variance");
  v.mutable_value().setConstant(variance);
}

ModelConfig small_with_background() {
  ModelConfig c = ModelConfig::small();
  c.nerf.enabled = true;
  c.nerf.D = 3;
  c.nerf.W = 32;
  c.nerf.skips = {1};
  return c;
}

}  // namespace

TEST_CASE("frozen colours equal render_rays within the dropped weight mass, per ray (with and without background)") {
  for (bool background : {false, true}) {
    CAPTURE(background);
    NeusModel model(background ? small_with_background() : ModelConfig::small(), 5);
    sharpen(model, 0.5f);
    const Tensorf rays = view_rays(12);
    const RenderOptions ro = small_render();
    const RenderResult full = render_rays(model, rays, ro);
    // Exact cache (nothing dropped): equal to rounding.
    const FrozenRays all = freeze_rays(model, rays, ro, 0.f);
    const Tensorf c0 = frozen_colour_infer(model, all);
    CHECK((c0 - full.rgb).cwiseAbs().maxCoeff() < 2e-5f);
    CHECK((all.depth - full.depth).cwiseAbs().maxCoeff() < 1e-4f);
    CHECK((all.weight_sum - full.weight_sum).cwiseAbs().maxCoeff() < 1e-5f);
    CHECK(all.dropped.maxCoeff() == 0.f);
    // Pruned caches: the bound |c_full - c_cached| <= dropped mass holds per ray and channel.
    for (float mw : {1e-4f, 1e-3f, 1e-2f}) {
      CAPTURE(mw);
      const FrozenRays fr = freeze_rays(model, rays, ro, mw);
      const Tensorf c = frozen_colour_infer(model, fr);
      CHECK(fr.kept() < all.kept());  // something was dropped
      CHECK(fr.dropped.maxCoeff() > 0.f);
      int violations = 0;
      for (Index r = 0; r < rays.rows(); ++r)
        for (int ch = 0; ch < 3; ++ch)
          if (std::abs(c(r, ch) - full.rgb(r, ch)) > fr.dropped(r, 0) + 2e-5f) ++violations;
      CHECK(violations == 0);
      MESSAGE("min_weight " << mw << ": kept " << fr.kept() << " of " << fr.total_samples << " samples, max dropped mass "
                            << fr.dropped.maxCoeff() << ", max |error| " << (c - full.rgb).cwiseAbs().maxCoeff());
    }
  }
}

TEST_CASE("a cache budget drops each ray's lightest samples while the dropped mass stays within it; the colour bound holds") {
  NeusModel model(small_with_background(), 5);
  sharpen(model, 0.5f);
  const Tensorf rays = view_rays(12);
  const RenderOptions ro = small_render();
  const RenderResult full = render_rays(model, rays, ro);
  const float mw = 1e-4f;
  const FrozenRays base = freeze_rays(model, rays, ro, mw);
  for (float budget : {1e-3f, 1e-2f}) {
    CAPTURE(budget);
    const FrozenRays fr = freeze_rays(model, rays, ro, mw, budget);
    REQUIRE(fr.n_rays == base.n_rays);
    CHECK(fr.kept() < base.kept());
    const Tensorf c = frozen_colour_infer(model, fr);
    int violations = 0, over_budget = 0, not_lightest = 0, not_greedy = 0;
    for (Index r = 0; r < rays.rows(); ++r) {
      for (int ch = 0; ch < 3; ++ch)
        if (std::abs(c(r, ch) - full.rgb(r, ch)) > fr.dropped(r, 0) + 2e-5f) ++violations;
      // Never more dropped than the budget, unless min_weight alone dropped more.
      if (fr.dropped(r, 0) > std::max(budget, base.dropped(r, 0)) + 1e-6f) ++over_budget;
      // The kept samples are the heaviest of the ray's min_weight ones, and one more would not fit.
      std::vector<float> all(base.weights.data() + base.offset[std::size_t(r)], base.weights.data() + base.offset[std::size_t(r) + 1]);
      std::vector<float> kept(fr.weights.data() + fr.offset[std::size_t(r)], fr.weights.data() + fr.offset[std::size_t(r) + 1]);
      std::sort(all.begin(), all.end(), std::greater<>());
      std::sort(kept.begin(), kept.end(), std::greater<>());
      if (kept.size() > all.size() || !std::equal(kept.begin(), kept.end(), all.begin())) ++not_lightest;
      if (!kept.empty() && kept.size() < all.size() && fr.dropped(r, 0) + kept.back() <= budget) ++not_greedy;
    }
    CHECK(violations == 0);
    CHECK(over_budget == 0);
    CHECK(not_lightest == 0);
    CHECK(not_greedy == 0);
    MESSAGE("budget " << budget << ": kept " << fr.kept() << " of " << base.kept() << " (min_weight " << mw
                      << " alone), max dropped mass " << fr.dropped.maxCoeff() << ", max |error| "
                      << (c - full.rgb).cwiseAbs().maxCoeff());
  }
}

TEST_CASE("the taped frozen colour has the cache's value and the full taped path's gradient w.r.t. the colour network") {
  NeusModel model(ModelConfig::small(), 6);
  sharpen(model, 0.45f);
  const Tensorf rays = view_rays(6);
  const RenderOptions ro = small_render();
  const FrozenRays fr = freeze_rays(model, rays, ro, 0.f);
  Tensorf G = Tensorf::Random(rays.rows(), 3);  // a fixed linear functional of the colours
  std::vector<ad::Var<float>> colour = model.group("color.");
  // Cached path.
  const ad::Var<float> cf = frozen_colour(model, fr);
  CHECK((cf.value() - frozen_colour_infer(model, fr)).cwiseAbs().maxCoeff() < 1e-6f);
  const auto g_cache = ad::grad(std::vector<ad::Var<float>>{ad::sum(ad::mul(cf, ad::constant(G)))}, colour);
  // Full taped renderer.
  const TrainRender tr = render_rays_train(model, rays, ro, 0);
  const auto g_full = ad::grad(std::vector<ad::Var<float>>{ad::sum(ad::mul(tr.rgb, ad::constant(G)))}, colour);
  REQUIRE(g_cache.size() == g_full.size());
  double num = 0, den = 0;
  for (std::size_t i = 0; i < colour.size(); ++i) {
    num += (g_cache[i].value() - g_full[i].value()).squaredNorm();
    den += g_full[i].value().squaredNorm();
  }
  CHECK(den > 0);
  CHECK(std::sqrt(num / den) < 1e-4);
  // Central finite differences on a few entries of the first colour layer.
  ad::Var<float> v = model.params().at("color.lin0.weight_v");
  const Tensorf gv = ad::grad(std::vector<ad::Var<float>>{ad::sum(ad::mul(frozen_colour(model, fr), ad::constant(G)))},
                              std::vector<ad::Var<float>>{v})[0].value();
  for (Index e : {Index(0), Index(7), Index(100)}) {
    const float h = 1e-2f, x0 = v.value().data()[e];
    v.mutable_value().data()[e] = x0 + h;
    const double fp = (frozen_colour_infer(model, fr).array() * G.array()).cast<double>().sum();
    v.mutable_value().data()[e] = x0 - h;
    const double fm = (frozen_colour_infer(model, fr).array() * G.array()).cast<double>().sum();
    v.mutable_value().data()[e] = x0;
    const double fd = (fp - fm) / (2 * h);
    CAPTURE(e);
    CHECK(std::abs(fd - gv.data()[e]) <= 2e-3 + 2e-2 * std::abs(fd));
  }
}

TEST_CASE("the frozen path reaches only the colour network; the taped extraction reaches the SDF network too") {
  NeusModel model(ModelConfig::small(), 7);
  sharpen(model, 0.45f);
  const RegularGrid g = make_grid(20, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const auto values = evaluate_grid(model, g);
  const auto mt = marching_tets(g, values.data(), 0.f);
  Mesh m;
  m.V = mt.V;
  m.F = mt.F;
  const Tensorf N = vertex_normals(m);
  ColourExtractionOptions co;
  co.render = small_render();
  const auto cams = sphere_cameras(4, 2.5, 32, 32, 0.9);
  const VisiblePairs vp = visible_pairs(model, m.V, N, cams, co);
  REQUIRE(vp.vertex.size() > 10);
  const ColourExtraction ce = colour_extraction(model, m.V, N, cams, co);
  const FrozenRays fr = freeze_rays(model, vp.rays, co.render, 1e-3f);
  const ad::Var<float> cf = vertex_colours_frozen(model, vp, fr, m.V.rows());
  const ad::Var<float> ct = vertex_colours_taped(model, vp, m.V.rows(), co);
  // Both equal the extraction's colours: the taped one to rounding, the frozen one within the largest
  // dropped mass (a mean of pair colours, each within its own bound).
  CHECK((ct.value() - ce.C.leftCols(3)).cwiseAbs().maxCoeff() < 2e-5f);
  CHECK((cf.value() - ce.C.leftCols(3)).cwiseAbs().maxCoeff() <= fr.dropped.maxCoeff() + 2e-5f);
  const auto sdf = model.group("sdf.");
  const auto col = model.group("color.");
  std::vector<ad::Var<float>> both = sdf;
  both.insert(both.end(), col.begin(), col.end());
  auto norm_of = [](const std::vector<ad::Var<float>>& gs, std::size_t b, std::size_t e) {
    double s = 0;
    for (std::size_t i = b; i < e; ++i) s += gs[i].value().squaredNorm();
    return s;
  };
  const auto gf = ad::grad(std::vector<ad::Var<float>>{ad::sum(cf)}, both);
  const auto gt = ad::grad(std::vector<ad::Var<float>>{ad::sum(ct)}, both);
  CHECK(norm_of(gf, 0, sdf.size()) == 0.0);
  CHECK(norm_of(gf, sdf.size(), both.size()) > 0.0);
  CHECK(norm_of(gt, 0, sdf.size()) > 0.0);
  CHECK(norm_of(gt, sdf.size(), both.size()) > 0.0);
}

TEST_CASE("freeze_rays gives the same bytes with 1 and 2 threads, and each ray its own render's colour, depth and evaluation counts") {
  NeusModel model(ModelConfig::small(), 8);
  const Tensorf rays = view_rays(24);  // 576 rays
  // Chunks of 256 (three) and of 16 (36, copied into the cache in five groups of at most 8).
  for (int chunk : {256, 16}) {
    CAPTURE(chunk);
    RenderOptions ro = small_render();
    ro.chunk_rays = chunk;
    FrozenRays a, b;
    {
      ThreadScope t(1);
      a = freeze_rays(model, rays, ro, 1e-3f);
    }
    {
      ThreadScope t(2);
      b = freeze_rays(model, rays, ro, 1e-3f);
    }
    CHECK(a.offset == b.offset);
    CHECK((a.points.array() == b.points.array()).all());
    CHECK((a.weights.array() == b.weights.array()).all());
    CHECK((a.features.array() == b.features.array()).all());
    CHECK((a.constant_rgb.array() == b.constant_rgb.array()).all());
    CHECK(a.placement_sdf == b.placement_sdf);
    CHECK(a.shading_sdf == b.shading_sdf);
    // The chunks are copied into place in parallel: every ray's cached colour, depth and evaluation
    // counts are its own render's (colour within the ray's dropped mass).
    const RenderResult full = render_rays(model, rays, ro);
    REQUIRE(a.offset.size() == std::size_t(rays.rows()) + 1);
    CHECK(a.offset.front() == 0);
    CHECK(a.offset.back() == a.kept());
    CHECK(std::is_sorted(a.offset.begin(), a.offset.end()));
    CHECK(a.placement_sdf == full.stats.placement_sdf);
    CHECK(a.shading_sdf == full.stats.shading_sdf);
    const Tensorf c = frozen_colour_infer(model, b);
    for (Index r = 0; r < rays.rows(); ++r) {
      CAPTURE(r);
      CHECK(std::abs(b.depth(r, 0) - full.depth(r, 0)) < 1e-4f);
      CHECK((c.row(r) - full.rgb.row(r)).cwiseAbs().maxCoeff() <= b.dropped(r, 0) + 2e-5f);
    }
  }
}

// With RenderOptions::fast_importance the fast sampler places a chunk's rays in two parts (fewer
// up-sampled samples where the grid allows, NeuS's count elsewhere), shades them apart and merges them
// back in ray order: each ray's cached samples, weights and frozen values are those it gets frozen on
// its own (the part a ray falls in depends on that ray alone), up to the last bits of the network's
// batches.
TEST_CASE("with fast_importance, a chunk's two parts are merged back in ray order: each ray as frozen alone") {
  NeusModel model(ModelConfig::small(), 8);
  const Tensorf rays = view_rays(12);  // 144 rays
  RenderOptions ro = small_render();
  ro.sampler = Sampler::fast;
  ro.fast_importance = 16;
  RenderOptions all_few = ro, all_full = ro;
  all_few.fast_check = 1e9f;
  all_full.fast_importance = 0;
  const FrozenRays f = freeze_rays(model, rays, ro, 1e-3f);
  const std::int64_t few = freeze_rays(model, rays, all_few, 1e-3f).shading_sdf, full = freeze_rays(model, rays, all_full, 1e-3f).shading_sdf;
  MESSAGE("SDF evaluations with gradient: " << few << " every ray 16 up-sampled samples, " << f.shading_sdf << " per ray's check, "
          << full << " every ray NeuS's count");
  CHECK(f.shading_sdf != few);  // both parts are there
  CHECK(f.shading_sdf != full);
  for (Index r = 0; r < rays.rows(); ++r) {
    CAPTURE(r);
    const FrozenRays one = freeze_rays(model, rays.middleRows(r, 1), ro, 1e-3f);
    const Index n = f.offset[std::size_t(r) + 1] - f.offset[std::size_t(r)];
    REQUIRE(one.kept() == n);
    CHECK(std::abs(one.depth(0, 0) - f.depth(r, 0)) <= 1e-5f);
    CHECK(std::abs(one.weight_sum(0, 0) - f.weight_sum(r, 0)) <= 1e-5f);
    CHECK((one.constant_rgb.row(0) - f.constant_rgb.row(r)).cwiseAbs().maxCoeff() <= 1e-5f);
    for (Index j = 0; j < n; ++j) {
      const Index k = f.offset[std::size_t(r)] + j;
      CHECK(std::abs(one.weights(j, 0) - f.weights(k, 0)) <= 1e-5f);
      CHECK((one.points.row(j) - f.points.row(k)).cwiseAbs().maxCoeff() == 0.f);
      CHECK((one.features.row(j) - f.features.row(k)).cwiseAbs().maxCoeff() <= 1e-4f);
    }
  }
}

}  // namespace test_frozen_density
