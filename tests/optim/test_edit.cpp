#include <doctest/doctest.h>

#include <string>
#include <vector>

#include <mneu/extract/extract.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/extract/colour_extraction.hpp>
#include <mneu/optim/edit.hpp>
#include <mneu/optim/scripted_edits.hpp>
#include "fixtures.hpp"

namespace test_edit {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

// The model's zero level set on a 16^3 grid, grey.
Mesh model_surface(const NeusModel& model) {
  Mesh m = grid_surface(model, 16);
  m.C = Tensorf::Constant(m.V.rows(), 4, 0.5f);
  return m;
}

optim::EditOptions small_edit(optim::EditMode mode) {
  optim::EditOptions eo;
  eo.mode = mode;
  eo.geometry.depths = {4};
  eo.geometry.iters_per_depth = 3;
  eo.geometry.target_samples = 2000;
  eo.geometry.eikonal_points = 128;
  eo.geometry.preserve_points = 128;
  eo.colour.iters = 3;
  eo.colour.batch = 32;
  eo.colour.aug_cameras = 2;
  eo.colour.render.n_samples = 8;
  eo.colour.render.n_importance = 8;
  eo.colour.render.up_sample_steps = 1;
  eo.cameras = sphere_cameras(2, 2.5, 16, 16, 0.9);
  eo.preservation.views = 1;
  eo.preservation.width = eo.preservation.height = 12;
  eo.preservation.render = eo.colour.render;
  return eo;
}

}  // namespace

TEST_CASE("an edit runs the stages its mode names, in order, and reports them in one schema") {
  NeusModel model(ModelConfig::small(), 1);
  const Mesh source = model_surface(model);
  Mesh target = source;
  for (Eigen::Index i = 0; i < target.V.rows(); ++i)
    if (target.V(i, 2) > 0.3f) {
      target.V(i, 2) += 0.03f;
      target.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
    }
  std::vector<std::string> stages;
  optim::EditCallbacks cb;
  cb.stage = [&](const std::string& s, const optim::EditReport&) { stages.push_back(s); };
  const optim::EditReport rep = optim::edit(model, source, target, small_edit(optim::EditMode::Both), cb);
  CHECK(stages == std::vector<std::string>{"match", "geometry", "colour", "metrics"});
  CHECK(rep.moved > 0);
  CHECK(rep.painted > 0);
  REQUIRE(rep.geometry);
  REQUIRE(rep.colour);
  REQUIRE(rep.preservation);
  const nlohmann::json j = rep.to_json();
  for (const char* k : {"mode", "edit", "diff", "chamfer_before", "chamfer_after", "chamfer_ratio",
                        "vertex_chamfer_before", "vertex_chamfer_after", "depths", "iters_per_depth", "lr",
                        "octree_nodes_per_depth", "node_evaluations", "node_evaluations_fraction", "missed_sign_changes",
                        "preserve_anchors", "painted_error_before", "painted_error_after",
                        "unpainted_error_before", "unpainted_error_after", "painted_pair_error_before",
                        "painted_pair_error_after", "painted_vertices_seen", "colour_pairs", "supervised_pairs", "cameras",
                        "color_iters", "color_lr", "preservation_psnr",
                        "preservation_object_psnr", "preservation"}) {
    CAPTURE(k);
    CHECK(j.contains(k));
  }
  CHECK(j["mode"] == "both");
  CHECK(j["diff"]["moved"].get<std::int64_t>() == rep.moved);
  CHECK(j["octree_nodes_per_depth"].size() == 1);
  CHECK(j["chamfer_after"].get<double>() == rep.geometry->chamfer_after);
  CHECK(j["preservation"]["region_points"].get<std::int64_t>() > 0);
  CHECK(!j.contains("seconds"));  // timings only when asked: they differ from run to run
  const nlohmann::json t = rep.to_json(true);
  for (const char* k : {"seconds", "geometry_seconds", "colour_seconds", "colour_cache_seconds", "colour_seconds_per_iter",
                        "metrics_seconds"}) {
    CAPTURE(k);
    CHECK(t.contains(k));
  }
  // A geometry edit has no colour keys, and none of the preservation without the metric.
  NeusModel m2(ModelConfig::small(), 1);
  optim::EditOptions go = small_edit(optim::EditMode::Geometry);
  go.measure_preservation = false;
  const nlohmann::json g = optim::edit(m2, source, target, go).to_json();
  CHECK(g.contains("chamfer_after"));
  CHECK(!g.contains("painted_error_after"));
  CHECK(!g.contains("preservation_psnr"));
}

// Paper Sec. 3.4: a colour edit subdivides the octree within the colour-edited area and colours the mesh
// extracted there. With colour_depth the colour stage supervises the target's vertices and those of the
// model's own surface on that octree near the painted vertices, and drives both towards the target.
TEST_CASE("a colour edit with colour_depth also supervises the model's surface extracted at the painted region") {
  const NeusModel start(ModelConfig::small(), 1);
  const Mesh source = model_surface(start);
  Mesh target = source;
  for (Eigen::Index i = 0; i < target.V.rows(); ++i)
    if (target.V(i, 2) > 0.25f) target.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
  // An extracted mesh's per-vertex scalar, as `mneu extract --colors` writes (the dense vertices have none).
  target.scalars.push_back({"views", std::vector<float>(std::size_t(target.V.rows()), 3.f)});
  optim::EditOptions eo = small_edit(optim::EditMode::Colour);
  eo.measure_preservation = false;
  eo.cameras = sphere_cameras(6, 2.5, 24, 24, 0.9);
  eo.colour.iters = 60;
  eo.colour.batch = 256;
  eo.colour.lr = 1e-2;
  NeusModel plain = start.clone();
  const optim::EditReport p = optim::edit(plain, source, target, eo);
  CHECK(p.dense_colour_vertices == 0);
  CHECK(p.colour_vertices == target.V.rows());
  eo.colour_depth = 6;
  NeusModel dense = start.clone();
  const optim::EditReport d = optim::edit(dense, source, target, eo);
  REQUIRE(d.colour);
  MESSAGE("target vertices " << target.V.rows() << ", dense " << d.dense_colour_vertices << "; painted error "
                             << d.colour->painted_error_before << " -> " << d.colour->painted_error_after);
  CHECK(d.dense_colour_vertices > target.V.rows() / 10);
  CHECK(d.colour_vertices == target.V.rows() + d.dense_colour_vertices);
  CHECK(d.to_json()["dense_colour_vertices"].get<std::int64_t>() == d.dense_colour_vertices);
  CHECK(d.colour->painted_vertices_seen > p.colour->painted_vertices_seen);
  CHECK(d.colour->painted_error_after < 0.7 * d.colour->painted_error_before);
  eo.colour_depth = 17;
  CHECK_THROWS_AS(optim::edit(dense, source, target, eo), Error);
}

TEST_CASE("an edit warns before any work when the target shows no change") {
  NeusModel model(ModelConfig::small(), 1);
  const Mesh source = model_surface(model);
  std::vector<std::string> warnings;
  optim::EditCallbacks cb;
  cb.warning = [&](const std::string& w) { warnings.push_back(w); };
  optim::EditOptions eo = small_edit(optim::EditMode::Geometry);
  eo.geometry.iters_per_depth = 1;
  eo.measure_preservation = false;
  optim::edit(model, source, source, eo, cb);
  REQUIRE(warnings.size() == 2);
  CHECK(warnings[0].find("no change detected") != std::string::npos);
  CHECK(warnings[1].find("no geometry change") != std::string::npos);
}

TEST_CASE("edit_summary_line reads the report's schema") {
  const nlohmann::json r{{"chamfer_before", 2e-3}, {"chamfer_after", 1e-4}, {"chamfer_ratio", 20.0},
                         {"preservation_psnr", 41.25}, {"preservation_object_psnr", 35.0}};
  CHECK(optim::edit_summary_line(r) ==
        "surface Chamfer 2.000e-03 -> 1.000e-04 (20.0x); preservation 41.2 dB (object pixels 35.0 dB)");
  CHECK(optim::edit_summary_line(nlohmann::json::object()).empty());
}

TEST_CASE("an edited vertex outside the unit sphere of a model with a background NeRF warns, and --strict refuses") {
  ModelConfig cfg = ModelConfig::small();
  cfg.nerf.enabled = true;
  NeusModel model(cfg, 1);
  const Mesh source = model_surface(model);
  Mesh target = source;
  Eigen::Index moved = 0;
  for (Eigen::Index i = 0; i < target.V.rows(); ++i)
    if (target.V(i, 0) > 0.2f && target.V(i, 1) > 0.2f && target.V(i, 2) > 0.2f)  // out to radius 1.05, inside the box
      target.V.row(i) *= 1.05f / target.V.row(i).norm(), ++moved;
  REQUIRE(moved > 0);
  optim::EditOptions eo = small_edit(optim::EditMode::Geometry);
  eo.geometry.iters_per_depth = 1;
  eo.measure_preservation = false;
  std::vector<std::string> warnings;
  optim::EditCallbacks cb;
  cb.warning = [&](const std::string& w) { warnings.push_back(w); };
  optim::edit(model, source, target, eo, cb);
  bool named = false;
  for (const auto& w : warnings) named = named || (w.find("outside the unit sphere") != std::string::npos &&
                                                   w.find(std::to_string(moved) + " of ") != std::string::npos);
  CHECK(named);
  eo.strict = true;
  NeusModel m2(cfg, 1);
  const Tensorf before = m2.params().at("sdf.lin0.weight_v").value();
  CHECK_THROWS_WITH(optim::edit(m2, source, target, eo), doctest::Contains("outside the unit sphere"));
  CHECK((m2.params().at("sdf.lin0.weight_v").value().array() == before.array()).all());
  // Without a background network nothing renders that space differently: no warning.
  NeusModel plain(ModelConfig::small(), 1);
  warnings.clear();
  eo.strict = false;
  optim::edit(plain, source, target, eo, cb);
  for (const auto& w : warnings) CHECK(w.find("outside the unit sphere") == std::string::npos);
}

TEST_CASE("add-then-paint: a red sphere added to the built-in scene renders red") {
  // The shipped model of the scene, its mesh, the scripted add (a sphere coloured add_rgb), edited in
  // both stages: the geometry, then the colours on the edited field's mesh, where the added part's
  // vertices (new geometry: moved or added target vertices, flag 2) are colour targets.
  const NeusModel base = load_model(std::string(MNEU_TEST_DATA) + "/models/scene_small.safetensors");
  RenderOptions ro;
  ro.n_samples = 24;
  ro.n_importance = 24;
  ro.up_sample_steps = 2;
  const auto cams = sphere_cameras(6, 2.5, 64, 64, 0.9);
  const Mesh src = test::coloured_grid_mesh(base, 40, cams, ro);
  const optim::ScriptedEdit e = optim::make_scripted_edit(src, optim::ScriptedEditKind::Add);
  NeusModel model = base.clone();
  optim::EditOptions eo;
  eo.mode = optim::EditMode::Both;
  eo.region = e.region;
  eo.painted = e.painted;  // none (the scripted add repaints nothing): the added part's colours come as new geometry
  eo.geometry.depths = {6};
  eo.geometry.iters_per_depth = 40;
  eo.geometry.lr = 3e-3;
  eo.geometry.target_samples = 20000;
  eo.geometry.eikonal_points = 1024;
  eo.colour.iters = 200;
  eo.colour.batch = 512;
  eo.colour.lr = 3e-3;
  eo.colour.aug_cameras = 6;
  eo.colour.render = ro;
  eo.colour.max_pairs = 12000;
  eo.cameras = cams;
  eo.measure_preservation = false;
  std::vector<std::string> warnings;
  optim::EditCallbacks cb;
  cb.warning = [&](const std::string& w) { warnings.push_back(w); };
  const optim::EditReport rep = optim::edit(model, src, e.target, eo, cb);
  REQUIRE(rep.geometry);
  REQUIRE(rep.colour);
  // Nothing was repainted, but the added part's colours are targets: no "no painted vertices" warning.
  CHECK(rep.painted == 0);
  for (const auto& w : warnings) CHECK(w.find("no painted vertices") == std::string::npos);
  const auto& c = *rep.colour;
  MESSAGE("surface Chamfer " << rep.geometry->chamfer_before << " -> " << rep.geometry->chamfer_after << "; added part ("
                             << c.new_geometry_vertices_seen << " vertices of " << rep.colour_vertices
                             << ") colour error in renders " << c.new_geometry_error_before << " -> " << c.new_geometry_error_after
                             << ", unpainted " << c.unpainted_error_before << " -> " << c.unpainted_error_after
                             << "; " << rep.seconds_geometry << " s + " << rep.seconds_colour << " s");
  CHECK(rep.geometry->chamfer_after < rep.geometry->chamfer_before);  // (coarse depths: the cut is not the point)
  CHECK(c.new_geometry_vertices_seen > 20);
  CHECK(c.new_geometry_error_before > 0.1);  // the network's own colour there is not the target's red
  CHECK(c.new_geometry_error_after <= 0.05);  // the figure
}

}  // namespace test_edit
