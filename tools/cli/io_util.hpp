#pragma once
// tools/cli/io_util.hpp: what the subcommands share about files.
//
// Outputs are checked before any work (Outputs): the name's extension is one the command writes and
// matches what it writes (a model is .safetensors, a mesh .ply or .obj, an array .npy, metrics .json),
// it is not one of the inputs, not a directory (or, for an output folder, not a file), not given twice,
// and an existing file is replaced only with --force; missing parent folders are created once every
// check has passed. Nothing the user gave is lost and a long run never fails at its end on a bad name.
//
// Model arguments (ModelArg) accept an mneu .safetensors or an official NeuS ckpt_NNNNNN.pth, with
// --scale and --scale-mat for what a .pth does not store (and a note saying what was assumed); a mesh,
// image or array given where a model is expected is named as such.
#include <CLI/CLI.hpp>
#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include <mneu/core/error.hpp>
#include <mneu/field/model.hpp>
#include "common.hpp"

namespace mneu::cli {

// What a file holds, from its first bytes (and, for OBJ, its name): "a PLY mesh", "a PNG image",
// "a .npy array", "an .npz archive", "an official NeuS checkpoint (.pth)", "an mneu model
// (.safetensors)", "a JSON file", "an EXR image", "an OBJ mesh"; "" when none of these.
std::string file_kind(const std::string& path);

// What an output of a command holds, for the extension check.
enum class OutKind { Model, Mesh, Array, Json, Text };

class Outputs {
 public:
  Outputs(std::vector<std::string> inputs, bool force) : inputs_(std::move(inputs)), force_(force) {}
  // A file the run writes through `option` ("-o", "--metrics").
  void file(const std::string& path, OutKind kind, const std::string& option = "-o");
  // A folder the run writes files into (created if missing); files(...) then names each file in it.
  void folder(const std::string& path, const std::string& option = "-o");
  void file_in_folder(const std::string& path);
  // Creates the missing parent folders (and output folders); call once every output is checked.
  void create_folders() const;

 private:
  void common(const std::string& path, const std::string& option);
  std::vector<std::string> inputs_, seen_, folders_;
  bool force_;
};

// The old single-file check (kept for the commands not yet on Outputs).
void check_output(const std::string& out, const std::vector<std::string>& inputs, bool force);

// A model argument and what an official checkpoint does not store.
struct ModelArg {
  std::string path;
  std::optional<float> scale;  // --scale: the SDF network's input scale (NeuS config sdf_network.scale)
  std::string scale_mat;       // --scale-mat: cameras_sphere.npz, or a NeuS/IDR folder holding one
  // Loads the model. For a .pth: what is not given is assumed (scale 1, scale_mat from `dataset_scale_mat`
  // when the command reads a NeuS/IDR dataset, else identity) and a note says so unless quiet.
  NeusModel load(const Globals& g, const std::optional<Eigen::Matrix4d>& dataset_scale_mat = std::nullopt,
                 const std::string& dataset = "") const;
  bool official() const;
  // For a .pth: whether load() assumes the scale / scale_mat (not given, not stored in the file).
  bool scale_assumed() const { return official() && !scale; }
  bool scale_mat_assumed(bool from_dataset = false) const { return official() && scale_mat.empty() && !from_dataset; }
};
// Declares the model argument (positional `name`, or an option such as "--model") with --scale and
// --scale-mat.
void bind_model(CLI::App& sub, ModelArg& m, const std::string& name = "model", bool required = true);

// scale_mat_0 of NeuS's cameras_sphere.npz (`path` may be the file or a NeuS/IDR folder holding it).
Eigen::Matrix4d read_scale_mat(const std::string& path, const std::string& option = "--scale-mat");

bool is_official_checkpoint(const std::string& path);
// Exists, is a file, and is not something other than a model (a mesh, an image, an array): Error otherwise.
void check_model_file(const std::string& path);

// Loads either kind of model file; `scale` only matters for, and must agree with, the file's SDF scale.
NeusModel load_model_arg(const std::string& path, std::optional<float> scale);
// The --scale option of commands that take a model.
void add_scale_option(CLI::App& sub, std::optional<float>& scale);

// The demo's shipped model: <binary>/../share/mneu/scene_small.safetensors where installed, else the
// source tree's copy (a binary in the build tree); "" when neither exists.
std::string demo_model_path();

// "mneu: note: ..." on stderr unless --quiet.
void note(const Globals& g, const std::string& text);

}  // namespace mneu::cli
