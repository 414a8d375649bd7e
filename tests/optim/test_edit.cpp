#include <doctest/doctest.h>

#include <string>
#include <vector>

#include <mneu/extract/extract.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/mesh/grid.hpp>
#include <mneu/mesh/marching_tets.hpp>
#include <mneu/optim/edit.hpp>

namespace test_edit {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

namespace {

// The model's zero level set on a 16^3 grid, grey.
Mesh model_surface(const NeusModel& model) {
  const RegularGrid g = make_grid(16, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));
  const auto values = evaluate_grid(model, g);
  const auto r = marching_tets(g, values.data(), 0.f);
  Mesh m;
  m.V = r.V;
  m.F = r.F;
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

}  // namespace test_edit
