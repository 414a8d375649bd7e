#include <doctest/doctest.h>

#include <algorithm>
#include <string>

#include <mneu/field/camera.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/mesh.hpp>
#include "neus_fixture.hpp"

namespace test_colour_extraction {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

TEST_CASE("a vertex seen by one camera gets the colour of an independent render of its ray") {
  NeusModel model(ModelConfig::small(), 11);
  const Mesh m = grid_surface(model, 24);
  const Tensorf N = vertex_normals(m);
  const Camera cam = look_at({0, 0, 2.5}, {0, 0, 0}, {0, 1, 0}, 64, 64, 0.9);
  RenderOptions ro;
  ro.n_samples = 32;
  ro.n_importance = 32;
  ro.up_sample_steps = 2;
  // No re-check: every pair keeps the render of the options given (a re-checked pair takes the exact one's).
  const ColourExtraction ce = colour_extraction(model, m.V, N, {cam}, {.eps = 0.2f, .recheck_margin = 0.f, .render = ro});
  int seen = 0, checked = 0;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    const Eigen::Vector3f p = m.V.row(i).transpose();
    const bool front = N.row(i).z() > 0;  // the camera looks down -z
    if (ce.views[std::size_t(i)] > 0) {
      ++seen;
      CHECK(front);  // the normal test never passes a back-facing vertex
      if (checked < 20) {
        // The ray o -> p rendered on its own.
        const Eigen::Vector3d o = cam.centre(), d = (p.cast<double>() - o).normalized();
        Tensorf ray(1, 6);
        ray << float(o.x()), float(o.y()), float(o.z()), float(d.x()), float(d.y()), float(d.z());
        const RenderResult rr = render_rays(model, ray, ro);
        CHECK(std::abs(rr.rgb(0, 0) - ce.C(i, 0)) < 1e-5f);
        CHECK(std::abs(rr.rgb(0, 2) - ce.C(i, 2)) < 1e-5f);
        CHECK(std::abs(rr.depth(0, 0) - float((p.cast<double>() - o).norm())) <= 0.2f);
        ++checked;
      }
    } else {
      CHECK(ce.C(i, 0) == 0.5f);  // the documented fallback
    }
  }
  CHECK(seen > 0);
  CHECK(seen < m.V.rows());  // the back of the sphere is not seen
}

TEST_CASE("the depth test rejects vertices hidden behind another surface") {
  // Two concentric spheres from a grid SDF are not possible with one network here; instead, a camera
  // placed inside the object sees every vertex from behind its surface: all fail a test.
  NeusModel model(ModelConfig::small(), 11);
  const Mesh m = grid_surface(model, 20);
  const Tensorf N = vertex_normals(m);
  Camera cam = look_at({0, 0, 0.05}, {0, 0, -1}, {0, 1, 0}, 64, 64, 2.5);
  const ColourExtraction ce = colour_extraction(model, m.V, N, {cam});
  for (float v : ce.views) CHECK(v == 0.f);
}

// The fast sampler's depths differ from the exact ones' by a little, so a pair near the depth test's
// tolerance could pass with one and fail with the other; such pairs are rendered again by the exact
// sampler (ColourExtractionOptions::recheck_margin, 0.1). On a soft field with a background NeRF, a
// sharp one and the trained small model: at most 0.2 % of the decisions differ from exact's, never more
// than without the re-check, and over the three at most half as many; with NeuS's sample count and with
// fewer up-sampled samples where the grid allows.
TEST_CASE("with the fast sampler the depth test decides as the exact sampler on all but a few borderline pairs") {
  struct C {
    std::string name;
    NeusModel model;
  };
  std::vector<C> cases;
  cases.push_back({"fixture soft (inv_s 22)", neus_fixture::fixture()});
  cases.push_back({"fixture sharp (inv_s 2000)", neus_fixture::fixture(2000)});
  cases.push_back({"scene_small", neus_fixture::scene_small()});
  const std::vector<Camera> cams = sphere_cameras(8, 2.5, 32, 32, 0.9);
  // NeuS's sample count, and fewer where the grid allows (RenderOptions::fast_importance).
  for (const int fewer : {0, 32}) {
    CAPTURE(fewer);
    int total_checked = 0, total_unchecked = 0;
    for (C& c : cases) {
      CAPTURE(c.name);
      const Mesh m = grid_surface(c.model, 24);
      const Tensorf N = vertex_normals(m);
      ColourExtractionOptions o;
      o.render.sampler = Sampler::exact;
      const VisiblePairs exact = visible_pairs(c.model, m.V, N, cams, o);
      o.render.sampler = Sampler::fast;
      o.render.fast_importance = fewer;
      const VisiblePairs fast = visible_pairs(c.model, m.V, N, cams, o);
      o.recheck_margin = 0.f;
      const VisiblePairs unchecked = visible_pairs(c.model, m.V, N, cams, o);
      auto differ = [&](const VisiblePairs& a) {
        std::vector<char> in(std::size_t(exact.candidates), 0), ia(std::size_t(exact.candidates), 0);
        for (std::int64_t k : exact.candidate) in[std::size_t(k)] = 1;
        for (std::int64_t k : a.candidate) ia[std::size_t(k)] = 1;
        int n = 0;
        for (std::size_t k = 0; k < in.size(); ++k) n += in[k] != ia[k];
        return n;
      };
      MESSAGE(c.name << ": " << exact.candidates << " candidate pairs, " << exact.vertex.size() << " kept by exact; decisions "
                     << "that differ: " << differ(fast) << " with the re-check, " << differ(unchecked) << " without");
      REQUIRE(fast.candidates == exact.candidates);
      CHECK(exact.vertex.size() > 100);
      const int df = differ(fast), du = differ(unchecked);
      CHECK(df <= du);
      CHECK(df <= exact.candidates / 500);
      total_checked += df;
      total_unchecked += du;
    }
    REQUIRE(total_unchecked > 0);
    CHECK(2 * total_checked <= total_unchecked);
  }
}

// The re-check's count and progress: a margin wider than any depth re-renders every candidate (then,
// with recheck_exact, the kept pairs and their colours are the exact sampler's, bit for bit: the same
// rays in the same chunks), a narrower one fewer; its progress runs after the fast pass's, in its own
// count, and ends at it.
TEST_CASE("colour extraction's re-check counts the pairs it re-renders and reports its own progress") {
  const NeusModel model = neus_fixture::fixture();
  const Mesh m = grid_surface(model, 24);
  const Tensorf N = vertex_normals(m);
  const std::vector<Camera> cams = sphere_cameras(8, 2.5, 32, 32, 0.9);
  std::vector<std::string> calls;  // "render done total" / "recheck done total", in call order
  ColourExtractionOptions o;
  o.render.sampler = Sampler::exact;
  const VisiblePairs exact = visible_pairs(model, m.V, N, cams, o);
  CHECK(exact.rechecked == 0);
  o.render.sampler = Sampler::fast;
  o.render.progress = [&](std::int64_t d, std::int64_t t) { calls.push_back("render " + std::to_string(d) + " " + std::to_string(t)); };
  o.recheck_progress = [&](std::int64_t d, std::int64_t t) { calls.push_back("recheck " + std::to_string(d) + " " + std::to_string(t)); };
  o.recheck_margin = 10.f;
  o.recheck_exact = true;
  const VisiblePairs all = visible_pairs(model, m.V, N, cams, o);
  o.recheck_exact = false;
  REQUIRE(exact.candidates > 100);
  CHECK(all.rechecked == exact.candidates);
  CHECK(all.candidate == exact.candidate);
  CHECK(all.rgb == exact.rgb);
  REQUIRE(!calls.empty());
  const std::string last_render = "render " + std::to_string(exact.candidates) + " " + std::to_string(exact.candidates);
  const std::string last_recheck = "recheck " + std::to_string(all.rechecked) + " " + std::to_string(all.rechecked);
  const auto first_recheck = std::find_if(calls.begin(), calls.end(), [](const std::string& c) { return c.rfind("recheck", 0) == 0; });
  REQUIRE(first_recheck != calls.begin());
  CHECK(*(first_recheck - 1) == last_render);
  CHECK(calls.back() == last_recheck);
  for (auto it = first_recheck; it != calls.end(); ++it) CHECK(it->rfind("recheck", 0) == 0);
  o.recheck_margin = 0.1f;
  const VisiblePairs some = visible_pairs(model, m.V, N, cams, o);
  o.recheck_margin = 0.02f;
  const VisiblePairs fewer = visible_pairs(model, m.V, N, cams, o);
  MESSAGE(exact.candidates << " candidates; re-rendered at margin 0.1: " << some.rechecked << ", at 0.02: " << fewer.rechecked);
  CHECK(some.rechecked > 0);
  CHECK(some.rechecked < exact.candidates);
  CHECK(fewer.rechecked <= some.rechecked);
  const ColourExtraction ce = colour_extraction(model, m.V, N, cams, o);
  CHECK(ce.rechecked == fewer.rechecked);
  CHECK(ce.pairs == std::int64_t(fewer.vertex.size()));
}

// The default re-check renders at NeuS's own sample distances with every sample the bound does not
// prove empty evaluated, and stops the ray at transmittance 1e-6: its colour misses only the weight of
// the provably empty samples (each of alpha ~1e-5, NeuS's guard: at most 128 x 1e-5 on a ray) and of
// what lies beyond the stop, so with every candidate re-checked the decisions are exact's and the
// colours within 1.3e-3 (a third of 1/255), on a soft field with a background NeRF and a sharp one.
TEST_CASE("the default re-check decides and colours as the exact sampler, to the weight beyond its stop") {
  for (float inv_s : {0.f, 2000.f}) {
    const NeusModel model = inv_s > 0 ? neus_fixture::fixture(inv_s) : neus_fixture::fixture();
    CAPTURE(inv_s);
    const Mesh m = grid_surface(model, 24);
    const Tensorf N = vertex_normals(m);
    const std::vector<Camera> cams = sphere_cameras(8, 2.5, 32, 32, 0.9);
    ColourExtractionOptions o;
    o.render.sampler = Sampler::exact;
    const VisiblePairs exact = visible_pairs(model, m.V, N, cams, o);
    o.render.sampler = Sampler::fast;
    o.recheck_margin = 10.f;
    const VisiblePairs all = visible_pairs(model, m.V, N, cams, o);
    REQUIRE(exact.candidates > 100);
    CHECK(all.rechecked == exact.candidates);
    CHECK(all.candidate == exact.candidate);
    REQUIRE(all.rgb.rows() == exact.rgb.rows());
    const float worst = (all.rgb - exact.rgb).cwiseAbs().maxCoeff();
    MESSAGE(exact.candidates << " candidates, " << exact.vertex.size() << " kept; largest colour difference " << worst);
    CHECK(worst <= 128 * 1e-5f + 1e-6f);
    o.recheck_termination = 1e-2f;  // a stop far earlier: the check above can see the stop's weight
    const VisiblePairs early = visible_pairs(model, m.V, N, cams, o);
    REQUIRE(early.rgb.rows() > 0);
    float worst_early = 0;
    for (std::size_t j = 0, k = 0; j < early.candidate.size() && k < exact.candidate.size();) {
      if (early.candidate[j] == exact.candidate[k]) {
        worst_early = std::max(worst_early, (early.rgb.row(Eigen::Index(j)) - exact.rgb.row(Eigen::Index(k))).cwiseAbs().maxCoeff());
        ++j, ++k;
      } else if (early.candidate[j] < exact.candidate[k]) {
        ++j;
      } else {
        ++k;
      }
    }
    MESSAGE("stopped at transmittance 1e-2: largest colour difference " << worst_early);
    CHECK(worst_early > worst);
  }
}

}  // namespace test_colour_extraction
