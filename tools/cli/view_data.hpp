#pragma once
// tools/cli/view_data.hpp: what `mneu view` and the static report (view_report.hpp) show, and how it
// reaches the page.
//
// Display frame: the scene's world, z up, the frame `mneu extract` writes meshes in (extract/space.hpp):
// x_display = S x_neus with S the first model's scale_mat (else the scale_mat the first mesh records,
// else the identity). Every mesh is read back into NeuS space by its own PLY comments (an edited mesh
// saved without them takes the first mesh's frame, as `mneu edit` does), then mapped by S. The page
// draws in this frame and sends cameras in it; the server maps rays to NeuS space for the renderer.
//
// Meshes after the first are edits of it: each carries the edit labels of mesh/edit_match.hpp (per
// vertex of the edited mesh: unchanged, moved, added, painted; per vertex of the first mesh: unchanged,
// moved, removed). A gradient mesh (`mneu grad`'s PLY) carries grad_mag and, for a geometry gradient,
// the vector dL/dV (gx gy gz) mapped to the display frame as a covector (A^-T g, A the linear part of
// the file -> display map); its parameter table is the report `mneu grad --json` prints.
//
// Payload (one per mesh, the same bytes over HTTP and base64 in the report): "MNV1", a little-endian
// uint32 L, L bytes of JSON header (padded with spaces to a multiple of 4), then the arrays the header
// lists ({"name", "type": "f32"|"u32"|"u8", "count", "offset"} from the end of the header), each
// padded to 4 bytes: position f32 3V (display frame), color u8 3V (when the mesh has colours), index
// u32 3F, label u8 V and source_label u8 V0 (edits), grad_mag f32 V and grad f32 3V (gradient mesh).
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include <mneu/mesh/mesh.hpp>

namespace mneu::cli::view {

// Label codes of the payload (and the page's colours).
enum class VertexLabel : std::uint8_t { Unchanged = 0, Moved = 1, Added = 2, Painted = 3 };
enum class SourceVertexLabel : std::uint8_t { Unchanged = 0, Moved = 1, Removed = 2 };

struct DisplayMesh {
  std::string name;  // the file name, as the page shows it
  std::string path;
  Mesh mesh;         // display frame
  // Edits of the first mesh: labels per vertex of this mesh and of the first mesh; empty otherwise.
  std::vector<std::uint8_t> labels, source_labels;
  nlohmann::json diff;  // counts and the summary line of the edit; null for the first mesh
  // Gradient mesh: grad_mag per vertex, dL/dV in the display frame (0 rows for a colour gradient).
  std::vector<float> grad_mag;
  Tensorf grad;
  double ramp_scale = 0;
  std::string grad_mode;
};

struct ViewData {
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();  // NeuS space -> display frame
  std::vector<DisplayMesh> meshes;                  // the first is the source of the others
  std::optional<DisplayMesh> grad;
  nlohmann::json grad_report;                       // `mneu grad --json`'s report, or null
  std::string grad_report_path;
};

struct ViewInputs {
  std::vector<std::string> meshes;
  std::string grad, grad_json;  // grad_json empty: the grad PLY's name with .json, when that file exists
  std::optional<Eigen::Matrix4d> model_scale_mat;  // the first model's
};

// Reads and checks every input (Error naming the file at the first problem) and computes the labels.
ViewData load_view_data(const ViewInputs& in);

// The report `mneu grad --json` printed: the first JSON value of the file (the "wrote ..." line that
// follows it is ignored), with a "params" table of {name, shape, norm, grad_norm, grad_max_abs, finite}.
nlohmann::json read_grad_report(const std::string& path);

// The payload above.
std::string encode_mesh(const DisplayMesh& m);
// What the page needs to know before fetching payloads: frame, meshes (name, vertices, faces, colours,
// diff), the gradient layer and its table.
nlohmann::json describe(const ViewData& d);

std::string base64(const std::string& bytes);

}  // namespace mneu::cli::view
