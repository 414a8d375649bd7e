// tests/field/test_render.cpp: NeuS's volume renderer against PyTorch, determinism, the training path.
//
// Reference: tests/data/neus/render_expected.npz (tools/fixtures/make_render_fixtures.py), NeuS's renderer
// in PyTorch on the fixture checkpoint, in float32 (f32_, PyTorch as it runs) and float64 (f64_).
// Error norm, per output and case: max_i |mneu_i - ref_i| / max_i |ref_i| over all rays and channels
// (the same norm as test_networks.cpp), against both references.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <map>

#include <mneu/autodiff/backward.hpp>
#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>

namespace test_render {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

const std::string kDir = std::string(MNEU_TEST_DATA) + "/neus/";

struct RenderFixture {
  std::map<std::string, NpyArray> npz = read_npz(kDir + "render_expected.npz");
  float scale = read_npz(kDir + "expected.npz").at("scale").values_f32().at(0);
  Tensorf rays() const { return npz.at("rays").tensor_f32(); }
  std::vector<double> ref(const std::string& k) const { return npz.at(k).values_f64(); }
  bool has(const std::string& k) const { return npz.count(k) > 0; }
};

// One case of the fixture: its render options and, for "sharp", the variance it sets.
struct Case {
  const char* name;
  int n_outside;
  bool white;
  float variance;  // NaN: the checkpoint's
};
const Case kCases[] = {{"black", 32, false, std::numeric_limits<float>::quiet_NaN()},
                       {"inner", 0, false, std::numeric_limits<float>::quiet_NaN()},
                       {"white", 0, true, std::numeric_limits<float>::quiet_NaN()},
                       {"sharp", 32, false, 0.55f}};

NeusModel load_fixture(const RenderFixture& f) {
  LoadOptions opt;
  opt.scale = f.scale;
  return load_model(kDir + "ckpt_001000.pth", opt);
}

void set_variance(NeusModel& m, float v) {
  ad::Var<float> var = m.params().at("variance");
  var.mutable_value().setConstant(v);
}

double rel_err(const Tensorf& a, const std::vector<double>& b) {
  REQUIRE(std::size_t(a.size()) == b.size());
  double num = 0, den = 0;
  for (std::size_t i = 0; i < b.size(); ++i) {
    num = std::max(num, std::abs(double(a.data()[i]) - b[i]));
    den = std::max(den, std::abs(b[i]));
  }
  return den > 0 ? num / den : num;
}

double max_abs_err(const Tensorf& a, const std::vector<double>& b) {
  REQUIRE(std::size_t(a.size()) == b.size());
  double e = 0;
  for (std::size_t i = 0; i < b.size(); ++i) e = std::max(e, std::abs(double(a.data()[i]) - b[i]));
  return e;
}

bool same_bytes(const Tensorf& a, const Tensorf& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(float) * std::size_t(a.size())) == 0;
}

// Rays that are not the fixture's: n rays from distance 2 .. 3 aimed within 0.5 of the centre.
Tensorf many_rays(int n) {
  Tensorf r(n, 6);
  for (int i = 0; i < n; ++i) {
    const double t = 2.399963 * i, z = 1.0 - 2.0 * (i + 0.5) / n, s = std::sqrt(1 - z * z);
    const Eigen::Vector3f o = Eigen::Vector3f(float(s * std::cos(t)), float(s * std::sin(t)), float(z)) * (2.f + float(i % 7) / 7.f);
    const Eigen::Vector3f target(0.5f * std::sin(0.7f * float(i)), 0.4f * std::cos(1.3f * float(i)), 0.2f * std::sin(2.1f * float(i)));
    r.row(i).head<3>() = o.transpose();
    r.row(i).tail<3>() = (target - o).normalized().transpose();
  }
  return r;
}

}  // namespace

TEST_CASE("render_rays matches PyTorch's NeuS renderer on the fixture checkpoint: colour within 1e-4") {
  const RenderFixture f;
  NeusModel m = load_fixture(f);
  const Tensorf rays = f.rays();
  REQUIRE(rays.rows() == 34);
  for (const Case& c : kCases) {
    const std::string k = c.name;
    CAPTURE(k);
    if (!std::isnan(c.variance)) set_variance(m, c.variance);
    RenderOptions opt;
    opt.sampler = Sampler::exact;  // PyTorch's sampler, bit for bit
    opt.n_outside = c.n_outside;
    opt.white_background = c.white;
    const RenderResult r = render_rays(m, rays, opt);
    auto both = [&](const std::string& what, const Tensorf& v, double tol) {
      const double e64 = rel_err(v, f.ref("f64_" + k + "_" + what)), e32 = rel_err(v, f.ref("f32_" + k + "_" + what));
      MESSAGE(k << " " << what << ": vs float64 " << e64 << ", vs PyTorch float32 " << e32);
      CHECK(e64 <= tol);
      CHECK(e32 <= tol);
    };
    both("rgb", r.rgb, 1e-4);
    both("depth", r.depth, 1e-4);
    both("weight_sum", r.weight_sum, 1e-4);
    both("normal", r.normal, 1e-4);

    // The sample distances themselves, for the rays the fixture kept (localizes a mismatch).
    const std::vector<std::int64_t> idx = f.npz.at("z_rays").values_i64();
    Tensorf sub(Eigen::Index(idx.size()), 6);
    for (std::size_t i = 0; i < idx.size(); ++i) sub.row(Eigen::Index(i)) = rays.row(Eigen::Index(idx[i]));
    const RaySamples rs = place_samples(m, sub, opt, 0, 0);
    REQUIRE(rs.z.cols() == 128);
    // float32 itself is 1.2e-4 from float64 on ray 33 (pointing away: every sample far outside, alpha a
    // difference of two sigmoids near 1), so mneu is held to PyTorch's float32 there.
    const double ez64 = max_abs_err(rs.z, f.ref("f64_" + k + "_z")), ez32 = max_abs_err(rs.z, f.ref("f32_" + k + "_z"));
    MESSAGE(k << " z after up-sampling: max |mneu - float64| " << ez64 << ", vs float32 " << ez32);
    CHECK(ez32 <= 5e-5);
    CHECK(ez64 <= 5e-4);
    if (c.n_outside > 0) {  // far / u for u down to 1e-3: thousands, so compared relatively
      REQUIRE(f.has("f64_" + k + "_z_out"));
      const double eo = rel_err(rs.z_out, f.ref("f64_" + k + "_z_out"));
      MESSAGE(k << " background z: vs float64 " << eo << ", vs float32 " << rel_err(rs.z_out, f.ref("f32_" + k + "_z_out")));
      CHECK(eo <= 1e-6);
    } else {
      CHECK(rs.z_out.size() == 0);
    }
  }
}

TEST_CASE("the fixture's rays hit and miss the surface, and white adds 1 - weight sum") {
  const RenderFixture f;
  const NeusModel m = load_fixture(f);
  RenderOptions opt;
  opt.n_outside = 0;
  const RenderResult r = render_rays(m, f.rays(), opt);
  for (int i = 0; i < 32; ++i) {  // (32, 33 point away from the sphere)
    CAPTURE(i);
    if (i >= 22 && i < 28)
      CHECK(r.weight_sum(i, 0) < 0.05f);  // passes 0.6 .. 0.95 from the centre
    else
      CHECK(r.weight_sum(i, 0) > 0.5f);  // through the negative blob
  }
  opt.white_background = true;
  const RenderResult w = render_rays(m, f.rays(), opt);
  const Tensorf expect = (r.rgb.array() + (1.f - r.weight_sum.array()).replicate(1, 3)).matrix();
  CHECK((w.rgb - expect).cwiseAbs().maxCoeff() <= 1e-6f);
}

TEST_CASE("render_rays is bit-identical with 1 and 2 threads, with and without perturbation") {
  const RenderFixture f;
  const NeusModel m = load_fixture(f);
  const Tensorf rays = many_rays(600);  // three chunks of 256 rays
  for (bool perturb : {false, true}) {
    CAPTURE(perturb);
    RenderOptions opt;
    opt.perturb = perturb;
    RenderResult r1, r2;
    {
      ThreadScope s(1);
      r1 = render_rays(m, rays, opt, 1234);
    }
    {
      ThreadScope s(2);
      r2 = render_rays(m, rays, opt, 1234);
    }
    CHECK(same_bytes(r1.rgb, r2.rgb));
    CHECK(same_bytes(r1.depth, r2.depth));
    CHECK(same_bytes(r1.weight_sum, r2.weight_sum));
    CHECK(same_bytes(r1.normal, r2.normal));
    if (perturb) {
      // The jitter is real and follows the seed.
      const RenderResult r3 = render_rays(m, rays, opt, 99);
      CHECK_FALSE(same_bytes(r1.depth, r3.depth));
      const RenderResult r4 = render_rays(m, rays, opt, 1234);
      CHECK(same_bytes(r1.depth, r4.depth));
      RenderOptions off;
      CHECK_FALSE(same_bytes(r1.depth, render_rays(m, rays, off).depth));
    }
  }
}

TEST_CASE("render_rays_train gives render_rays's colour and weight sum, and its gradient reaches every group") {
  const RenderFixture f;
  NeusModel m = load_fixture(f);
  const Tensorf rays = f.rays();
  for (const Case& c : {kCases[0], kCases[2]}) {  // with background (black), and white without it
    const std::string k = c.name;
    CAPTURE(k);
    RenderOptions opt;
    opt.sampler = Sampler::exact;  // the training render evaluates every sample
    opt.n_outside = c.n_outside;
    opt.white_background = c.white;
    const RenderResult ref = render_rays(m, rays, opt);
    const TrainRender tr = render_rays_train(m, rays, opt, 0);
    REQUIRE(tr.rgb.value().rows() == rays.rows());
    const float erg = (tr.rgb.value() - ref.rgb).cwiseAbs().maxCoeff();
    const float ews = (tr.weight_sum.value() - ref.weight_sum).cwiseAbs().maxCoeff();
    MESSAGE(k << ": |train - inference| rgb " << erg << ", weight sum " << ews);
    CHECK(erg <= 1e-5f);
    CHECK(ews <= 1e-5f);
    CHECK(std::isfinite(tr.eikonal.value()(0, 0)));
    CHECK(tr.eikonal.value()(0, 0) > 0.f);

    const ad::Var<float> loss = ad::sum(tr.rgb) + tr.eikonal;
    m.params().zero_grad();
    ad::backward(loss);
    auto nonzero = [&](const std::string& prefix) {
      int n = 0, with = 0;
      for (const auto& p : m.group(prefix)) {
        ++n;
        if (p.grad().defined() && p.grad().value().cwiseAbs().maxCoeff() > 0.f) ++with;
        else if (c.n_outside > 0) MESSAGE("no gradient reaches " << p.name());
      }
      MESSAGE(k << ": gradient reaches " << with << "/" << n << " '" << prefix << "' tensors");
      return std::pair{n, with};
    };
    for (const char* g : {NeusModel::kSdf, NeusModel::kColor, NeusModel::kVariance}) {
      const auto [n, with] = nonzero(g);
      CHECK(n > 0);
      CHECK(with == n);
    }
    const auto [n, with] = nonzero(NeusModel::kNerf);
    CHECK(n > 0);
    if (c.n_outside > 0) CHECK(with == n);
    else CHECK(with == 0);  // no background samples, nothing reaches the NeRF
  }
}

TEST_CASE("the variance gradient of the training render agrees with finite differences of render_rays") {
  // Sample placement does not depend on the variance (up-sampling uses its own inv_s), so the render is
  // a smooth function of it and a central difference checks the taped alpha chain. Without background
  // (whose weights would take what the surface leaves), the weight sum of a hit moves strongly with
  // inv_s; the colour term adds the colour chain.
  const RenderFixture f;
  NeusModel m = load_fixture(f);
  const Tensorf rays = f.rays();
  RenderOptions opt;
  opt.sampler = Sampler::exact;  // the central difference differentiates render_rays: no pruning
  opt.n_outside = 0;
  Tensorf wts(rays.rows(), 3);
  for (Eigen::Index i = 0; i < wts.rows(); ++i) wts.row(i) << 1.f, -0.5f, 0.25f;
  const TrainRender tr = render_rays_train(m, rays, opt, 0);
  m.params().zero_grad();
  ad::backward(ad::sum(ad::mul(tr.rgb, ad::constant(wts))) + ad::sum(tr.weight_sum));
  const double analytic = m.variance().grad().value()(0, 0);
  const float v0 = m.variance().value()(0, 0), h = 4e-3f;
  auto loss = [&](float v) {
    set_variance(m, v);
    const RenderResult r = render_rays(m, rays, opt);
    return (r.rgb.cast<double>().array() * wts.cast<double>().array()).sum() + r.weight_sum.cast<double>().sum();
  };
  const double fd = (loss(v0 + h) - loss(v0 - h)) / (2.0 * double(h));
  set_variance(m, v0);
  MESSAGE("d(loss)/d(variance): tape " << analytic << ", central difference " << fd);
  CHECK(std::abs(fd) > 0.1);
  CHECK(std::abs(analytic - fd) <= 2e-3 * std::abs(fd));
}

TEST_CASE("bad rays are refused with mneu::Error") {
  const RenderFixture f;
  const NeusModel m = load_fixture(f);
  const RenderOptions opt;
  CHECK_THROWS_AS(render_rays(m, Tensorf::Zero(4, 5), opt), Error);
  CHECK_THROWS_AS(render_rays_train(m, Tensorf::Zero(4, 7), opt, 0), Error);
  Tensorf r = f.rays().topRows(4);
  r(2, 4) = std::numeric_limits<float>::quiet_NaN();
  CHECK_THROWS_AS(render_rays(m, r, opt), Error);
  CHECK_THROWS_AS(render_rays_train(m, r, opt, 0), Error);
  r(2, 4) = std::numeric_limits<float>::infinity();
  CHECK_THROWS_AS(render_rays(m, r, opt), Error);
  r(2, 4) = 0.f;
  r.row(1).tail<3>().setZero();  // no direction: near and far would be 0 / 0
  CHECK_THROWS_AS(render_rays(m, r, opt), Error);
  CHECK_THROWS_AS(render_rays_train(m, r, opt, 0), Error);
  // No rays: empty results, no error.
  const RenderResult e = render_rays(m, Tensorf(0, 6), opt);
  CHECK(e.rgb.rows() == 0);
  CHECK(e.normal.cols() == 3);
}

}  // namespace test_render
