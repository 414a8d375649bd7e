// The one JSON schema of an edit's report (optim/edit.hpp) and its one-line summary.
#include <mneu/optim/edit.hpp>

#include <algorithm>
#include <cstdio>

namespace mneu::optim {

using nlohmann::json;

namespace {

void geometry_json(json& j, const GeometryEditReport& g, const GeometryEditOptions& o) {
  j["chamfer_before"] = g.chamfer_before;
  j["chamfer_after"] = g.chamfer_after;
  j["chamfer_ratio"] = g.chamfer_before / std::max(g.chamfer_after, 1e-30);
  j["vertex_chamfer_before"] = g.vertex_chamfer_before;
  j["vertex_chamfer_after"] = g.vertex_chamfer_after;
  j["depths"] = o.depths;
  j["iters_per_depth"] = o.iters_per_depth;
  j["lr"] = o.lr;
  j["preserve_weight"] = o.preserve_weight;
  j["refresh_every"] = o.refresh_every;
  j["node_schedule"] = o.node_schedule_per_node ? "per-node" : "band";
  j["octree_nodes_per_depth"] = g.nodes_per_depth;
  j["node_evaluations"] = g.nodes_evaluated;
  j["node_evaluations_fraction"] = double(g.nodes_evaluated) / double(std::max<std::int64_t>(g.nodes_stepped, 1));
  j["missed_sign_changes"] = g.missed_sign_changes;
  j["backprop_nodes"] = o.backprop_nodes;
  j["backprop_nodes_fraction"] = double(g.backprop_nodes) / double(std::max<std::int64_t>(g.crossing_nodes, 1));
  j["preserve_anchors"] = g.preserve_anchors;
  j["full_passes"] = g.full_passes;
  j["steps"] = g.steps;
  j["lr_final"] = g.lr_final;
  json backs = json::array();
  for (const StepBack& b : g.step_backs)
    backs.push_back({{"depth", b.depth}, {"iter", b.iter}, {"back_to", b.back_to}, {"reason", b.reason},
                     {"lr_before", b.lr_before}, {"lr_after", b.lr_after}});
  j["step_backs"] = backs;
}

void colour_json(json& j, const ColourEditReport& c, const ColourEditOptions& o) {
  j["painted_error_before"] = c.painted_error_before;
  j["painted_error_after"] = c.painted_error_after;
  j["unpainted_error_before"] = c.unpainted_error_before;
  j["unpainted_error_after"] = c.unpainted_error_after;
  j["painted_pair_error_before"] = c.painted_pair_error_before;
  j["painted_pair_error_after"] = c.painted_pair_error_after;
  j["painted_vertices_seen"] = c.painted_vertices_seen;
  j["colour_pairs"] = c.pairs;
  j["supervised_pairs"] = c.supervised_pairs;
  j["cameras"] = c.cameras;
  j["color_iters"] = o.iters;
  j["color_lr"] = o.lr;
  j["color_loss"] = to_string(o.loss);
  j["unpainted_targets"] = o.keep_unpainted_renders ? "render" : "vertex";
  j["new_geometry_error_before"] = c.new_geometry_error_before;
  j["new_geometry_error_after"] = c.new_geometry_error_after;
  j["new_geometry_vertices_seen"] = c.new_geometry_vertices_seen;
}

void preservation_json(json& j, const PreservationReport& p) {
  j["preservation_psnr"] = p.psnr;
  j["preservation_object_psnr"] = p.object_psnr;
  j["preservation"] = {{"views", p.views},           {"width", p.width},
                       {"height", p.height},         {"radius", p.radius},
                       {"margin", p.margin},         {"pixels_kept", p.pixels_kept},
                       {"pixels_total", p.pixels_total}, {"object_pixels_kept", p.object_pixels_kept},
                       {"region_points", p.region_points}};
}

}  // namespace

json EditReport::to_json(bool timings) const {
  json j{{"mode", to_string(mode)},
         {"edit", summary},
         {"diff", {{"unchanged", unchanged}, {"moved", moved}, {"added", added}, {"removed", removed}, {"painted", painted}}}};
  if (geometry) geometry_json(j, *geometry, geometry_options);
  if (colour) {
    colour_json(j, *colour, colour_options);
    j["colour_vertices"] = colour_vertices;
    j["dense_colour_vertices"] = dense_colour_vertices;
  }
  if (preservation) preservation_json(j, *preservation);
  if (!timings) return j;
  j["seconds"] = seconds;
  if (geometry) j["geometry_seconds"] = seconds_geometry;
  if (colour) {
    j["colour_seconds"] = seconds_colour;
    j["colour_cache_seconds"] = colour->seconds_cache;
    j["colour_seconds_per_iter"] = colour->seconds_per_iter;
  }
  if (preservation) j["metrics_seconds"] = seconds_metrics;
  return j;
}

std::string edit_summary_line(const json& r) {
  std::string s;
  char b[160];
  auto num = [&](const char* k) { return r.contains(k) && r[k].is_number() ? r[k].get<double>() : 0.0; };
  if (r.contains("chamfer_after")) {
    std::snprintf(b, sizeof b, "surface Chamfer %.3e -> %.3e (%.1fx)", num("chamfer_before"), num("chamfer_after"),
                  num("chamfer_ratio"));
    s += b;
  }
  if (r.contains("painted_error_after")) {
    std::snprintf(b, sizeof b, "%spainted colour error %.3f -> %.3f (unpainted %.3f -> %.3f)", s.empty() ? "" : "; ",
                  num("painted_error_before"), num("painted_error_after"), num("unpainted_error_before"),
                  num("unpainted_error_after"));
    s += b;
  }
  if (r.contains("new_geometry_vertices_seen") && num("new_geometry_vertices_seen") > 0) {
    std::snprintf(b, sizeof b, "%snew geometry's colour error %.3f -> %.3f", s.empty() ? "" : "; ", num("new_geometry_error_before"),
                  num("new_geometry_error_after"));
    s += b;
  }
  if (r.contains("preservation_psnr")) {
    std::snprintf(b, sizeof b, "%spreservation %.1f dB (object pixels %.1f dB)", s.empty() ? "" : "; ",
                  num("preservation_psnr"), num("preservation_object_psnr"));
    s += b;
  }
  return s;
}

}  // namespace mneu::optim
