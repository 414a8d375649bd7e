#pragma once
// tools/cli/view_report.hpp: the static report index.html that `mneu demo` and `mneu edit --run-dir`
// leave in their directory: the viewer of `mneu view` (the same page, three.js inline) with the meshes,
// their edit labels, the renders and the metrics embedded (base64 and JSON), so that it works from
// file:// with nothing beside it. Meshes are embedded until their payloads reach kMaxEmbeddedBytes; the
// page names those left out (open them with `mneu view`). The report's camera views: each render with a
// known camera carries it, and clicking the render sets the mesh view to the same camera.
#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <mneu/field/camera.hpp>
#include "common.hpp"

namespace mneu::cli::view {

constexpr std::size_t kMaxEmbeddedBytes = std::size_t(48) << 20;

struct ReportImage {
  std::string caption, group, path;
  std::optional<Camera> camera;  // NeuS space, when known
};

struct ReportInput {
  std::string dir, title;
  std::vector<std::string> meshes;  // the first is the source of the others
  std::optional<Eigen::Matrix4d> scale_mat;
  std::vector<ReportImage> images;
  nlohmann::json metrics;           // shown as a table beside the renders; null for none
  std::string three_dir;            // empty: Debian's
};

// Writes dir/index.html (atomically) and returns its path. Error when an input cannot be read.
std::string write_report(const ReportInput& in);

// The end of `mneu demo`: the report of the demo's directory as the demo leaves it (source.ply,
// edit_NAME.ply, render_NAME_{before,after}.png, summary.png, metrics.json, model). Never throws: a
// report that cannot be written is a warning (the demo's outputs are all there).
void write_demo_report(const std::string& dir, const Globals& g);

// The end of `mneu edit`: with --run-dir, renders the model before and after the edit from a view of
// the edited region and writes the report beside the run record; without it, does nothing. Never throws.
void write_edit_report(const Globals& g, const std::string& model, const std::string& source, const std::string& target,
                       const std::string& edited_model, const std::string& metrics);

}  // namespace mneu::cli::view
