#include <doctest/doctest.h>

#include <mneu/field/camera.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/optim/colour_edit.hpp>
#include <mneu/optim/colour_editor.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/autodiff/var.hpp>
#include <mneu/field/render.hpp>
#include "fixtures.hpp"

namespace test_colour_edit {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

constexpr int kCiColourIters = 400;  // CI size; `mneu bench edit` runs the defaults

namespace {
RenderOptions test_render() {
  RenderOptions ro;
  ro.n_samples = 16;
  ro.n_importance = 16;
  ro.up_sample_steps = 2;
  return ro;
}
}  // namespace

TEST_CASE("a colour edit paints the field where the mesh was painted and only the colour network moves") {
  NeusModel model(ModelConfig::small(), 2);
  {
    // A density as sharp as a trained model's (inv_s = exp(5) instead of the init's exp(3)), so that the
    // frozen-density cache prunes as it does in practice.
    ad::Var<float> v = model.params().at("variance");
    v.mutable_value().setConstant(0.5f);
  }
  const Tensorf sdf_before = model.params().at("sdf.lin0.weight_v").value();
  Mesh m = grid_surface(model, 20);
  const RenderOptions ro = test_render();
  const auto cams = sphere_cameras(8, 2.5, 48, 48, 0.9);
  m.C = colour_extraction(model, m.V, vertex_normals(m), cams, {.render = ro}).C;
  // Paint a cap red.
  std::vector<std::uint8_t> painted(std::size_t(m.V.rows()), 0);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (m.V(i, 2) > 0.25f) {
      painted[std::size_t(i)] = 1;
      m.C.row(i).head<3>() << 0.9f, 0.1f, 0.1f;
    }
  optim::ColourEditOptions o;  // the paper's loss weight 0.2, Adam 1e-3, >= 1/4 painted per batch
  o.iters = kCiColourIters;
  o.batch = 256;
  o.render = ro;
  o.aug_cameras = 30;
  const auto rep = optim::colour_edit(model, m, painted, cams, o);
  MESSAGE("painted error " << rep.painted_error_before << " -> " << rep.painted_error_after << " (per pair "
                           << rep.painted_pair_error_before << " -> " << rep.painted_pair_error_after << "), unpainted "
                           << rep.unpainted_error_before << " -> " << rep.unpainted_error_after << "; cache "
                           << rep.cached_samples << " of " << rep.total_samples << " samples, "
                           << rep.seconds_per_iter * 1e3 << " ms/iter");
  CHECK(rep.painted_pairs > 0);
  CHECK(rep.cameras == 8 + 30);
  CHECK(rep.painted_error_before > 0.2);
  CHECK(rep.painted_error_after < 0.05);    // the figure
  CHECK(rep.unpainted_error_after < 0.05);
  CHECK((model.params().at("sdf.lin0.weight_v").value().array() == sdf_before.array()).all());
}

TEST_CASE("a colour edit of a mesh without colours is a clear error") {
  NeusModel model(ModelConfig::small(), 2);
  Mesh m;
  m.V = Tensorf::Random(3, 3);
  m.F.resize(1, 3);
  m.F << 0, 1, 2;
  CHECK_THROWS_WITH(optim::colour_edit(model, m, {0, 0, 0}, sphere_cameras(2, 2.5, 8, 8, 0.9), {}),
                    doctest::Contains("no vertex colours"));
}

TEST_CASE("a colour edit whose loss becomes NaN stops with a clear error") {
  NeusModel model(ModelConfig::small(), 2);
  Mesh m = grid_surface(model, 20);
  m.C = Tensorf::Constant(m.V.rows(), 4, 0.5f);
  std::vector<std::uint8_t> painted(std::size_t(m.V.rows()), 1);
  ad::Var<float> b = model.params().at("color.lin0.bias");
  b.mutable_value()(0, 0) = NAN;  // poisons every colour the network outputs
  optim::ColourEditOptions o;
  o.iters = 3;
  o.batch = 16;
  o.aug_cameras = 2;
  o.render.n_samples = 8;
  o.render.n_importance = 8;
  o.render.up_sample_steps = 1;
  CHECK_THROWS_WITH(optim::colour_edit(model, m, painted, sphere_cameras(2, 2.5, 16, 16, 0.9), o),
                    doctest::Contains("loss became NaN"));
}

TEST_CASE("unpainted pairs keep the source model's own renders; vertex-colour targets would flatten its shading") {
  // A colour edit with nothing painted: with keep_unpainted_renders the field is already at the loss's
  // minimum (up to the cache's pruning) and its renders stay; with the vertex colours (a mean over views)
  // as targets, it is pulled away from its own view-dependent look everywhere.
  const Camera probe = look_at(Eigen::Vector3d(0.3, 0.2, -2.5), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitY(), 24, 24, 0.6);
  const Tensorf rays(camera_rays(probe));
  double change[2] = {0, 0};
  for (int keep = 0; keep < 2; ++keep) {
    NeusModel model(ModelConfig::small(), 2);
    ad::Var<float> v = model.params().at("variance");
    v.mutable_value().setConstant(0.5f);
    // A strongly view-dependent look (as trained models have: highlights): the view-direction inputs'
    // weights of the colour network's first layer scaled up.
    ad::Var<float> w0 = model.params().at("color.lin0.weight_v");
    w0.mutable_value().middleCols(3, 3 * (1 + 2 * model.config().color.multires_view)) *= 6.f;
    Mesh m = grid_surface(model, 20);
    const RenderOptions ro = test_render();
    const auto cams = sphere_cameras(8, 2.5, 32, 32, 0.9);
    m.C = colour_extraction(model, m.V, vertex_normals(m), cams, {.render = ro}).C;
    const Tensorf before = render_rays(model, rays, ro).rgb;
    optim::ColourEditOptions o;
    o.iters = 150;
    o.batch = 256;
    o.render = ro;
    o.keep_unpainted_renders = keep == 1;
    optim::colour_edit(model, m, std::vector<std::uint8_t>(std::size_t(m.V.rows()), 0), cams, o);
    change[keep] = std::sqrt((render_rays(model, rays, ro).rgb - before).squaredNorm() / double(before.size()));
  }
  MESSAGE("rms change of a render: vertex-colour targets " << change[0] << ", own renders " << change[1]);
  CHECK(change[0] > 0.001);  // measured 0.0031: the flattening this test would catch
  CHECK(change[1] < 0.1 * change[0]);  // measured 0.00011
}

TEST_CASE("a dry colour step changes nothing: the next step is the same step, with the same gradients") {
  NeusModel model(ModelConfig::small(), 2);
  Mesh m = grid_surface(model, 20);
  m.C = Tensorf::Constant(m.V.rows(), 4, 0.5f);
  std::vector<std::uint8_t> painted(std::size_t(m.V.rows()), 0);
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (m.V(i, 2) > 0.25f) painted[std::size_t(i)] = 1, m.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
  optim::ColourEditOptions o;
  o.batch = 64;
  o.aug_cameras = 4;
  o.render = test_render();
  optim::ColourEditor editor(model, m, painted, sphere_cameras(4, 2.5, 24, 24, 0.9), o);
  const auto steps = test::dry_then_real_step(editor, model, "color.lin0.weight_v");
  const optim::ColourStep &dry = steps.dry, &real = steps.real;
  CHECK(real.batch == dry.batch);
  CHECK((real.d_rgb.array() == dry.d_rgb.array()).all());
  // dL/d(rendered colour): one row per batch entry, finite, not all zero.
  CHECK(real.d_rgb.rows() == o.batch);
  CHECK(real.d_rgb.allFinite());
  CHECK(real.d_rgb.cwiseAbs().maxCoeff() > 0);
}

namespace {
// A model with a density as sharp as a trained one's, its surface mesh coloured by extraction, and the
// painted flags of `target` against it (classify_edit at colour tolerance tol).
struct Recolour {
  NeusModel model{ModelConfig::small(), 2};
  Mesh source;
  RenderOptions ro = test_render();
  std::vector<Camera> cams = sphere_cameras(8, 2.5, 48, 48, 0.9);
  Recolour() {
    ad::Var<float> v = model.params().at("variance");
    v.mutable_value().setConstant(0.5f);
    source = grid_surface(model, 20);
    source.C = colour_extraction(model, source.V, vertex_normals(source), cams, {.render = ro}).C;
  }
  optim::ColourEditReport edit(const Mesh& target, double tol, optim::ColourLoss loss = optim::ColourLoss::Pair) {
    const EditDiff d = classify_edit(source, target, EditMatchOptions{.color_tol = tol});
    optim::ColourEditOptions o;
    o.iters = kCiColourIters;
    o.batch = 256;
    o.render = ro;
    o.loss = loss;
    return optim::colour_edit(model, target, d.painted, cams, o);
  }
};
}  // namespace

TEST_CASE("a global recolour (every vertex 0.8 x as bright) reaches 0.03 mean error on every vertex") {
  Recolour r;
  Mesh target = r.source;
  target.C.leftCols<3>() *= 0.8f;
  const auto rep = r.edit(target, 0.01);
  MESSAGE("painted error " << rep.painted_error_before << " -> " << rep.painted_error_after << " on "
                           << rep.painted_vertices_seen << " vertices, unpainted " << rep.unpainted_error_after);
  CHECK(rep.painted_vertices_seen > 0);
  CHECK(rep.painted_error_before > 0.05);
  CHECK(rep.painted_error_after <= 0.03);
}

TEST_CASE("a subtle recolour (0.02 per channel on a cap) lands within 0.03 while the rest holds") {
  Recolour r;
  Mesh target = r.source;
  for (Eigen::Index i = 0; i < target.V.rows(); ++i)
    if (target.V(i, 2) > 0.25f) target.C.row(i).head<3>() = (target.C.row(i).head<3>().array() + 0.02f).min(1.f).matrix();
  // At the default tolerance (0.05) nothing reads as painted; at 0.01 the cap does.
  CHECK(classify_edit(r.source, target).n_painted == 0);
  const auto rep = r.edit(target, 0.01);
  MESSAGE("painted error " << rep.painted_error_before << " -> " << rep.painted_error_after << " on "
                           << rep.painted_vertices_seen << " vertices, unpainted " << rep.unpainted_error_before << " -> "
                           << rep.unpainted_error_after);
  CHECK(rep.painted_vertices_seen > 0);
  CHECK(rep.painted_error_after <= 0.03);
  CHECK(rep.painted_error_after < 0.6 * rep.painted_error_before);  // the colours moved, not only stayed near
  CHECK(rep.unpainted_error_after <= rep.unpainted_error_before + 0.01);
}

TEST_CASE("the paper's colour loss on vertex colours paints the field too") {
  Recolour r;
  Mesh target = r.source;
  for (Eigen::Index i = 0; i < target.V.rows(); ++i)
    if (target.V(i, 2) > 0.25f) target.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
  const auto rep = r.edit(target, 0.05, optim::ColourLoss::Vertex);
  MESSAGE("per-vertex loss: painted error " << rep.painted_error_before << " -> " << rep.painted_error_after
                                            << ", unpainted " << rep.unpainted_error_after);
  CHECK(rep.painted_error_before > 0.2);
  CHECK(rep.painted_error_after < 0.05);
}

}  // namespace test_colour_edit
