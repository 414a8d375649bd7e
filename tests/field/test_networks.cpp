// tests/field/test_networks.cpp: NeuS's networks against PyTorch, the geometric init, determinism.
//
// Error norm used against PyTorch: per tensor, max_i |mneu_i - ref_i| / max_i |ref_i|, with ref the
// fixture's float64 evaluation of the checkpoint's float32 weights (tools/fixtures/make_neus_fixtures.py),
// and again against PyTorch's own float32 evaluation.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>
#include <numbers>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/model.hpp>

namespace test_networks {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

const std::string kDir = std::string(MNEU_TEST_DATA) + "/neus/";

struct Fixture {
  std::map<std::string, NpyArray> npz = read_npz(kDir + "expected.npz");
  Tensorf in(const std::string& k) const { return npz.at(k).tensor_f32(); }
  std::vector<double> ref(const std::string& k) const { return npz.at(k).values_f64(); }
  float scale() const { return npz.at("scale").values_f32().at(0); }
};

double rel_err(const Tensorf& a, const std::vector<double>& b) {
  REQUIRE(std::size_t(a.size()) == b.size());
  double num = 0, den = 0;
  for (std::size_t i = 0; i < b.size(); ++i) {
    num = std::max(num, std::abs(double(a.data()[i]) - b[i]));
    den = std::max(den, std::abs(b[i]));
  }
  return den > 0 ? num / den : num;
}

// Checks a against both references (f64_ and f32_ prefixes) and reports the errors.
void check_both(const Fixture& f, const std::string& key, const Tensorf& a, double tol = 1e-5) {
  const double e64 = rel_err(a, f.ref("f64_" + key)), e32 = rel_err(a, f.ref("f32_" + key));
  MESSAGE(key << ": vs float64 " << e64 << ", vs PyTorch float32 " << e32);
  CHECK(e64 <= tol);
  CHECK(e32 <= tol);
}

Tensorf flip_channels(const Tensorf& c) { return c.rowwise().reverse(); }  // RGB <-> BGR

NeusModel load_fixture(const Fixture& f) {
  LoadOptions opt;
  opt.scale = f.scale();
  return load_model(kDir + "ckpt_001000.pth", opt);
}

}  // namespace

TEST_CASE("the fixture checkpoint's architecture is read from its shapes") {
  const Fixture f;
  const NeusModel m = load_fixture(f);
  const ModelConfig& c = m.config();
  CHECK(c.sdf.n_layers == 4);
  CHECK(c.sdf.d_hidden == 48);
  CHECK(c.sdf.d_out == 17);
  CHECK(c.sdf.multires == 6);
  CHECK(c.sdf.skip_in == std::vector<int>{2});
  CHECK(c.sdf.scale == f.scale());
  CHECK(c.color.d_feature == 16);
  CHECK(c.color.n_layers == 2);
  CHECK(c.color.d_hidden == 32);
  CHECK(c.color.multires_view == 4);
  CHECK(c.nerf.enabled);
  CHECK(c.nerf.D == 4);
  CHECK(c.nerf.W == 32);
  CHECK(c.nerf.multires == 10);
  CHECK(c.nerf.multires_view == 4);
  CHECK(c.nerf.skips == std::vector<int>{2});
  CHECK(c.color_order == "bgr");
  CHECK(c.scale_mat == Eigen::Matrix4d::Identity());
  CHECK(m.has_background());
  CHECK(m.inv_s() == doctest::Approx(f.ref("inv_s")[0]).epsilon(1e-6));
}

TEST_CASE("sdf, gradient, feature, colour and background of a checkpoint match PyTorch to 1e-5") {
  const Fixture f;
  const NeusModel m = load_fixture(f);
  const Tensorf pts = f.in("points"), dirs = f.in("view_dirs");
  const SdfValues v = m.sdf_infer(pts);
  check_both(f, "sdf", v.sdf);
  check_both(f, "gradient", v.gradient);
  check_both(f, "feature", v.feature);
  // The fixture keeps the network's order (B, G, R); mneu answers R, G, B.
  check_both(f, "color", flip_channels(m.color_infer(pts, v.gradient, dirs, v.feature)));
  const BackgroundValues bg = m.background_infer(f.in("nerf_points"), f.in("nerf_dirs"));
  check_both(f, "nerf_alpha", bg.alpha);
  check_both(f, "nerf_rgb", flip_channels(bg.rgb));

  // The sdf-only query (last layer cut to its sdf row) and the tape path agree as well.
  CHECK(rel_err(m.sdf_infer(pts, false, false).sdf, f.ref("f64_sdf")) <= 1e-5);
  {
    const SdfOutput o = m.sdf_forward(ad::constant(pts), true);
    CHECK(rel_err(o.sdf.value(), f.ref("f64_sdf")) <= 1e-5);
    CHECK(rel_err(o.gradient.value(), f.ref("f64_gradient")) <= 1e-5);
    CHECK(rel_err(o.feature.value(), f.ref("f64_feature")) <= 1e-5);
    const ad::Var<float> c = m.color_forward(ad::constant(pts), o.gradient, ad::constant(dirs), o.feature);
    CHECK(rel_err(flip_channels(c.value()), f.ref("f64_color")) <= 1e-5);
    const NerfOutput n = m.background_forward(f.in("nerf_points"), f.in("nerf_dirs"));
    CHECK(rel_err(n.alpha.value(), f.ref("f64_nerf_alpha")) <= 1e-5);
    CHECK(rel_err(flip_channels(n.rgb.value()), f.ref("f64_nerf_rgb")) <= 1e-5);
  }
}

TEST_CASE("parameter gradients of sdf, normal, colour and background losses match PyTorch (second order)") {
  const Fixture f;
  NeusModel m = load_fixture(f);
  const Tensorf pts = f.in("points"), dirs = f.in("view_dirs");
  auto check_group = [&](const std::string& loss, const std::string& prefix) {
    int n = 0;
    double worst = 0;
    std::string worst_name;
    for (const auto& p : m.group(prefix)) {
      REQUIRE(p.grad().defined());
      const double e64 = rel_err(p.grad().value(), f.ref("f64_" + loss + "_" + p.name()));
      const double e32 = rel_err(p.grad().value(), f.ref("f32_" + loss + "_" + p.name()));
      INFO(loss << " d/d " << p.name() << ": vs float64 " << e64 << ", vs float32 " << e32);
      CHECK(e64 <= 1e-5);
      CHECK(e32 <= 1e-5);
      if (std::max(e64, e32) > worst) {
        worst = std::max(e64, e32);
        worst_name = p.name();
      }
      ++n;
    }
    MESSAGE(loss << " gradients of " << n << " '" << prefix << "' tensors: worst error " << worst << " (" << worst_name << ")");
    CHECK(n > 0);
  };
  SUBCASE("L1 = sum(sdf R1) + sum(grad_x sdf R2) reaches every sdf parameter exactly") {
    const SdfOutput o = m.sdf_forward(ad::constant(pts), true);
    const ad::Var<float> L = ad::sum(o.sdf * ad::constant(f.in("R1"))) + ad::sum(o.gradient * ad::constant(f.in("R2")));
    m.params().zero_grad();
    ad::backward(L);
    check_group("L1", "sdf.");
  }
  SUBCASE("L1 on the sdf-only tape (the last layer cut to its sdf row) reaches every sdf parameter as exactly") {
    const SdfOutput o = m.sdf_forward(ad::constant(pts), true, false);
    REQUIRE_FALSE(o.feature.defined());
    CHECK(rel_err(o.sdf.value(), f.ref("f64_sdf")) <= 1e-5);
    CHECK(rel_err(o.gradient.value(), f.ref("f64_gradient")) <= 1e-5);
    const ad::Var<float> L = ad::sum(o.sdf * ad::constant(f.in("R1"))) + ad::sum(o.gradient * ad::constant(f.in("R2")));
    m.params().zero_grad();
    ad::backward(L);
    check_group("L1", "sdf.");  // the feature rows of the last layer included: PyTorch's are zero there
  }
  SUBCASE("L2 = sum(colour R3) reaches the colour network and, through normals and features, the sdf network") {
    const SdfOutput o = m.sdf_forward(ad::constant(pts), true);
    const ad::Var<float> c = m.color_forward(ad::constant(pts), o.gradient, ad::constant(dirs), o.feature);
    const ad::Var<float> L = ad::sum(c * ad::constant(flip_channels(f.in("R3"))));  // R3 weighs B, G, R
    m.params().zero_grad();
    ad::backward(L);
    check_group("L2", "sdf.");
    check_group("L2", "color.");
  }
  SUBCASE("L3 = sum(alpha R4) + sum(rgb R5) reaches every background parameter") {
    const NerfOutput o = m.background_forward(f.in("nerf_points"), f.in("nerf_dirs"));
    const ad::Var<float> L =
        ad::sum(o.alpha * ad::constant(f.in("R4"))) + ad::sum(o.rgb * ad::constant(flip_channels(f.in("R5"))));
    m.params().zero_grad();
    ad::backward(L);
    check_group("L3", "nerf.");
  }
}

namespace {

// n directions spread over the sphere (Fibonacci lattice).
Tensorf sphere_directions(int n) {
  Tensorf d(n, 3);
  const double ga = std::numbers::pi * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < n; ++i) {
    const double z = 1.0 - 2.0 * (i + 0.5) / n, r = std::sqrt(1.0 - z * z);
    d(i, 0) = float(r * std::cos(ga * i));
    d(i, 1) = float(r * std::sin(ga * i));
    d(i, 2) = float(z);
  }
  return d;
}

}  // namespace

TEST_CASE("geometric init gives a sphere of radius about 0.5: sdf < 0 inside, rising with radius, |grad| near 1") {
  // What the reference's own init gives (PyTorch, fields.py at the reference sizes, torch seeds 0..15,
  // these 400 directions and radii; mneu's seeds 0..15 in brackets): sdf(0) -0.24 .. -0.16 (-0.24 ..
  // -0.15); every ray crosses zero once, at mean radius 0.32 .. 0.61 (0.33 .. 0.58), mean of means 0.45
  // (0.44); max |sdf| at r = 0.5 0.08 .. 0.31 (0.10 .. 0.44); sdf(1) - sdf(0) >= 0.33 (0.38); dips
  // between neighbouring radii down to -0.005 (-0.010); mean |grad| for r in [0.4, 0.6] 0.63 .. 1.11
  // (0.66 .. 1.18), mean 0.85 (0.87). So "a sphere of radius 0.5" holds on average over random draws;
  // NEUS.md's "-0.15 at the centre, +0.18 at r = 0.5" is one draw. The bounds below hold for all 32 runs;
  // mneu's draws differ from torch's (different generators), only the distributions match.
  const int nd = 400, nr = 21;  // radii 0, 0.05, ..., 1.0 along every direction
  const Tensorf dirs = sphere_directions(nd);
  Tensorf pts(nd * nr, 3);
  for (int i = 0; i < nd; ++i)
    for (int k = 0; k < nr; ++k) pts.row(i * nr + k) = dirs.row(i) * (0.05f * k);
  for (std::uint64_t seed : {0u, 1u, 2u, 3u}) {
    CAPTURE(seed);
    const NeusModel m(ModelConfig::neus(), seed);
    const SdfValues v = m.sdf_infer(pts, true, false);
    auto sdf = [&](int i, int k) { return double(v.sdf(i * nr + k, 0)); };
    double max_at_half = 0, min_step = 1e9, zero_r = 0, gsum = 0, min_rise = 1e9;
    int crossings = 0, ng = 0;
    for (int i = 0; i < nd; ++i) {
      max_at_half = std::max(max_at_half, std::abs(sdf(i, 10)));
      min_rise = std::min(min_rise, sdf(i, nr - 1) - sdf(i, 0));
      for (int k = 1; k < nr; ++k) {
        min_step = std::min(min_step, sdf(i, k) - sdf(i, k - 1));
        if (sdf(i, k - 1) < 0 && sdf(i, k) >= 0) {  // the first crossing, linearly interpolated
          zero_r += 0.05 * (k - 1) + 0.05 * -sdf(i, k - 1) / (sdf(i, k) - sdf(i, k - 1));
          ++crossings;
          break;
        }
      }
      for (int k = 8; k <= 12; ++k, ++ng) gsum += v.gradient.row(i * nr + k).norm();  // r in [0.4, 0.6]
    }
    zero_r /= std::max(crossings, 1);
    const double gmean = gsum / ng;
    MESSAGE("seed " << seed << ": sdf(0) = " << sdf(0, 0) << "; zero crossing on " << crossings << "/" << nd
                    << " rays at mean radius " << zero_r << "; max |sdf| at r = 0.5: " << max_at_half
                    << "; sdf(1) - sdf(0) >= " << min_rise << "; steps >= " << min_step
                    << "; mean |grad| for r in [0.4, 0.6]: " << gmean);
    CHECK(sdf(0, 0) < -0.1);
    CHECK(sdf(0, 0) > -0.3);
    CHECK(crossings == nd);  // every ray leaves the inside once within r <= 1
    CHECK(std::abs(zero_r - 0.5) <= 0.2);
    CHECK(max_at_half <= 0.5);
    CHECK(min_rise > 0.3);    // sdf rises with radius ...
    CHECK(min_step > -0.02);  // ... with at most tiny dips between neighbouring radii
    CHECK(std::abs(gmean - 1.0) <= 0.4);
  }
}

TEST_CASE("model init and inference are bit-identical for 1 and 2 threads") {
  struct Run {
    std::vector<Tensorf> params, outputs;
  };
  auto run = [](int threads) {
    ThreadScope scope(threads);
    const NeusModel m(ModelConfig::neus(), 11);
    Run r;
    for (const auto& p : m.params().all()) r.params.push_back(p.value());
    const int n = 1500;  // several chunks of 256 and a partial one
    Tensorf pts(n, 3), dirs(n, 3);
    for (int i = 0; i < n; ++i) {
      const double t = 0.37 * i;
      pts.row(i) << float(0.9 * std::sin(t)), float(0.8 * std::cos(1.3 * t)), float(0.7 * std::sin(0.7 * t + 1));
      const double dn = std::sqrt(1.0 + 0.09);
      dirs.row(i) << float(std::cos(t) / dn), float(std::sin(t) / dn), float(0.3 / dn);
    }
    const SdfValues v = m.sdf_infer(pts);
    r.outputs = {v.sdf, v.gradient, v.feature, m.color_infer(pts, v.gradient, dirs, v.feature),
                 m.sdf_infer(pts, false, false).sdf};
    const BackgroundValues bg = m.background_infer(pts * 3.f, dirs);
    r.outputs.push_back(bg.alpha);
    r.outputs.push_back(bg.rgb);
    return r;
  };
  const Run a = run(1), b = run(2);
  REQUIRE(a.params.size() == b.params.size());
  for (std::size_t i = 0; i < a.params.size(); ++i)
    CHECK(std::memcmp(a.params[i].data(), b.params[i].data(), sizeof(float) * std::size_t(a.params[i].size())) == 0);
  REQUIRE(a.outputs.size() == b.outputs.size());
  for (std::size_t i = 0; i < a.outputs.size(); ++i) {
    CAPTURE(i);
    REQUIRE(a.outputs[i].size() == b.outputs[i].size());
    CHECK(std::memcmp(a.outputs[i].data(), b.outputs[i].data(), sizeof(float) * std::size_t(a.outputs[i].size())) == 0);
  }
}

TEST_CASE("init depends on the seed and on nothing else") {
  const NeusModel a(ModelConfig::small(), 1), b(ModelConfig::small(), 1), c(ModelConfig::small(), 2);
  const auto& v = a.params().at("sdf.lin1.weight_v").value();
  CHECK(v == b.params().at("sdf.lin1.weight_v").value());
  CHECK(v != c.params().at("sdf.lin1.weight_v").value());
  CHECK(a.params().at("variance").value()(0, 0) == 0.3f);
  // weight norm's g = ||v_row|| at init, so W = v.
  const auto& g = a.params().at("color.lin0.weight_g").value();
  const auto& cv = a.params().at("color.lin0.weight_v").value();
  for (Eigen::Index r = 0; r < cv.rows(); ++r) CHECK(g(r, 0) == doctest::Approx(cv.row(r).norm()).epsilon(1e-6));
  // PyTorch's default Linear bound 1 / sqrt(in).
  CHECK(cv.cwiseAbs().maxCoeff() <= 1.f / std::sqrt(float(cv.cols())));
  CHECK(cv.cwiseAbs().maxCoeff() > 0.9f / std::sqrt(float(cv.cols())));
}

TEST_CASE("parameter names and groups follow the reference's modules") {
  const NeusModel m(ModelConfig::neus(), 0);
  CHECK(m.params().contains("sdf.lin0.weight_v"));
  CHECK(m.params().at("sdf.lin0.weight_v").value().cols() == 39);
  CHECK(m.params().at("sdf.lin3.weight_v").value().rows() == 217);  // feeds the skip layer
  CHECK(m.params().at("sdf.lin4.weight_v").value().cols() == 256);
  CHECK(m.params().at("sdf.lin8.weight_v").value().rows() == 257);
  CHECK(m.params().at("color.lin0.weight_v").value().cols() == 289);
  CHECK(m.params().at("color.lin4.weight_v").value().rows() == 3);
  CHECK(m.params().at("nerf.pts_linears.0.weight").value().cols() == 84);
  CHECK(m.params().at("nerf.pts_linears.5.weight").value().cols() == 340);
  CHECK(m.params().at("nerf.views_linears.0.weight").value().cols() == 283);
  CHECK(m.params().at("nerf.views_linears.0.weight").value().rows() == 128);
  CHECK(m.params().at("nerf.rgb_linear.weight").value().cols() == 128);
  std::size_t n = 0;
  for (const char* g : {NeusModel::kSdf, NeusModel::kColor, NeusModel::kVariance, NeusModel::kNerf}) n += m.group(g).size();
  CHECK(n == m.params().all().size());
  CHECK(m.params().all().size() == 67);  // NEUS.md: 67 model tensors
  CHECK(m.params().count() > 1400000);
  CHECK(m.params().count() < 1420000);
  MESSAGE("reference model: " << m.params().count() << " floats; small preset: "
                              << NeusModel(ModelConfig::small(), 0).params().count());
}


// The networks keep their inference weights (normalised and packed) between calls while the parameters'
// values stay the same (field/networks.hpp, PreparedCache): a change of any value, made in place as an
// optimiser makes it, must show in the next call exactly as in a model that never prepared anything.
TEST_CASE("inference sees every in-place change of a parameter: results equal a fresh copy's, bit for bit") {
  NeusModel m(ModelConfig::neus(), 21);
  const int n = 300;  // a full chunk and a partial one
  Tensorf pts(n, 3), dirs(n, 3);
  for (int i = 0; i < n; ++i) {
    const double t = 0.41 * i;
    pts.row(i) << float(0.8 * std::sin(t)), float(0.7 * std::cos(1.1 * t)), float(0.6 * std::sin(0.5 * t + 2));
    dirs.row(i) = Eigen::RowVector3f(float(std::cos(t)), float(std::sin(t)), 0.4f).normalized();
  }
  auto outputs = [&](const NeusModel& model) {
    const SdfValues v = model.sdf_infer(pts);
    const BackgroundValues bg = model.background_infer(pts * 3.f, dirs);
    return std::vector<Tensorf>{v.sdf, v.gradient, v.feature, model.sdf_infer(pts, false, false).sdf,
                                model.color_infer(pts, v.gradient, dirs, v.feature), bg.alpha, bg.rgb};
  };
  auto same = [](const Tensorf& a, const Tensorf& b) {
    return a.rows() == b.rows() && a.cols() == b.cols() &&
           std::memcmp(a.data(), b.data(), sizeof(float) * std::size_t(a.size())) == 0;
  };
  std::vector<Tensorf> before = outputs(m);
  // Each parameter feeds these outputs (indices into outputs()).
  const std::vector<std::pair<std::string, std::vector<int>>> changes = {
      {"sdf.lin2.weight_v", {0, 1, 2, 3, 4}}, {"sdf.lin8.bias", {0, 2, 3, 4}}, {"sdf.lin0.weight_g", {0, 1, 2, 3, 4}},
      {"color.lin1.weight_g", {4}},           {"color.lin3.weight_v", {4}},    {"nerf.pts_linears.3.weight", {5, 6}},
      {"nerf.rgb_linear.weight", {6}}};
  for (const auto& change : changes) {
    const std::string& name = change.first;  // (not a structured binding: CAPTURE's lambda takes it)
    const std::vector<int>& affected = change.second;
    CAPTURE(name);
    ad::Var<float> p = m.params().at(name);
    p.mutable_value().row(0).array() += 0.01f;  // in place, as Adam's step writes (not a scale: weight norm undoes it)
    const std::vector<Tensorf> now = outputs(m), fresh = outputs(m.clone());
    for (std::size_t i = 0; i < now.size(); ++i) {
      CAPTURE(i);
      CHECK(same(now[i], fresh[i]));
      const bool feeds = std::find(affected.begin(), affected.end(), int(i)) != affected.end();
      CHECK(same(now[i], before[i]) == !feeds);
    }
    before = now;
  }
}

}  // namespace test_networks
