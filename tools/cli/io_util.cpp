#include "io_util.hpp"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <Eigen/LU>

#include <mneu/core/npy.hpp>
#include "options.hpp"

namespace mneu::cli {

namespace fs = std::filesystem;

namespace {

std::string lower_ext(const std::string& path) {
  std::string e = fs::path(path).extension().string();
  for (auto& c : e) c = char(std::tolower(static_cast<unsigned char>(c)));
  return e;
}

struct KindSpec {
  const char* what;                // "a model", "a mesh"
  std::vector<std::string> exts;   // accepted extensions, the first is the one suggested
};

const KindSpec& spec(OutKind k) {
  static const KindSpec model{"a model", {".safetensors"}}, mesh{"a mesh", {".ply", ".obj"}},
      array{"an array", {".npy"}}, json{"JSON", {".json"}}, text{"text", {}};
  switch (k) {
    case OutKind::Model: return model;
    case OutKind::Mesh: return mesh;
    case OutKind::Array: return array;
    case OutKind::Json: return json;
    default: return text;
  }
}

// What a known extension means to mneu, for "x.ply would be read as a mesh".
std::string extension_means(const std::string& ext) {
  if (ext == ".ply" || ext == ".obj") return "a mesh";
  if (ext == ".safetensors") return "a model";
  if (ext == ".pth" || ext == ".pt") return "a PyTorch checkpoint (mneu writes .safetensors models)";
  if (ext == ".npy" || ext == ".npz") return "an array";
  if (ext == ".json") return "JSON";
  if (ext == ".png" || ext == ".exr" || ext == ".jpg") return "an image";
  return "";
}

bool equivalent_existing(const std::string& a, const std::string& b) {
  std::error_code ec;
  return !a.empty() && fs::exists(a, ec) && fs::exists(b, ec) && fs::equivalent(a, b, ec);
}

std::string abs_norm(const std::string& p) {
  std::error_code ec;
  const fs::path a = fs::absolute(p, ec);
  return (ec ? fs::path(p) : a).lexically_normal().string();
}

// The nearest existing ancestor of a path's parent must be a writable folder.
void check_parent(const std::string& path) {
  fs::path parent = fs::path(abs_norm(path)).parent_path();
  std::error_code ec;
  while (!parent.empty() && !fs::exists(parent, ec)) parent = parent.parent_path();
  if (parent.empty()) return;
  if (!fs::is_directory(parent, ec))
    throw Error(path, "", "cannot be created: " + parent.string() + " is a file, not a folder");
  if (::access(parent.c_str(), W_OK) != 0)
    throw Error(path, "", "cannot be written: the folder " + parent.string() + " is not writable");
}

}  // namespace

std::string file_kind(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return "";
  char b[64] = {};
  f.read(b, sizeof b);
  const std::size_t n = std::size_t(f.gcount());
  auto starts = [&](const char* m, std::size_t len) { return n >= len && std::memcmp(b, m, len) == 0; };
  if (starts("ply\n", 4) || starts("ply\r", 4)) return "a PLY mesh";
  if (starts("\x89PNG", 4)) return "a PNG image";
  if (starts("\x93NUMPY", 6)) return "a .npy array";
  if (starts("\x76\x2f\x31\x01", 4)) return "an EXR image";
  if (starts("PK\x03\x04", 4) && n >= 30) {
    // A zip: the first entry's name tells an .npz (arrays) from a torch.save checkpoint (data.pkl, data/).
    const std::size_t len = std::size_t(std::uint8_t(b[26])) | std::size_t(std::uint8_t(b[27])) << 8;
    std::string name(std::min(len, std::size_t(256)), '\0');
    f.clear();
    f.seekg(30);
    f.read(name.data(), std::streamsize(name.size()));
    if (name.size() >= 4 && name.compare(name.size() - 4, 4, ".npy") == 0) return "an .npz archive";
    return "an official NeuS checkpoint (.pth)";
  }
  if (n >= 9 && b[8] == '{') return "an mneu model (.safetensors)";
  std::size_t i = 0;
  while (i < n && std::isspace(static_cast<unsigned char>(b[i]))) ++i;
  if (i < n && (b[i] == '{' || b[i] == '[')) return "a JSON file";
  if (lower_ext(path) == ".obj") return "an OBJ mesh";
  return "";
}

// ---- outputs ----

void Outputs::common(const std::string& path, const std::string& option) {
  if (path.empty()) throw UsageError(option + " needs a file name");
  const std::string norm = abs_norm(path);
  if (std::find(seen_.begin(), seen_.end(), norm) != seen_.end())
    throw UsageError(path + " is named as two outputs; give each output its own name");
  seen_.push_back(norm);
  for (const auto& in : inputs_)
    if (equivalent_existing(in, path) || (!in.empty() && abs_norm(in) == norm))
      throw Error(path, "", "is also an input; mneu never overwrites its inputs");
  check_parent(path);
}

void Outputs::file(const std::string& path, OutKind kind, const std::string& option) {
  common(path, option);
  const KindSpec& s = spec(kind);
  const std::string ext = lower_ext(path);
  if (!s.exts.empty() && std::find(s.exts.begin(), s.exts.end(), ext) == s.exts.end()) {
    std::string list;
    for (std::size_t i = 0; i < s.exts.size(); ++i) list += (i ? " or " : "") + s.exts[i];
    const std::string means = extension_means(ext);
    throw UsageError(option + " " + path + ": this command writes " + s.what + " there, so the name must end in " + list +
                     (ext.empty() ? " (it has no extension)"
                                  : means.empty() ? " ('" + ext + "' is not one mneu writes)"
                                                  : " (" + ext + " is " + means + ")") +
                     "; e.g. " + fs::path(path).replace_extension(s.exts.front()).string());
  }
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw Error(path, "", "is a folder, expected a file name (" + option + ")");
  if (!force_ && fs::exists(path, ec)) throw Error(path, "", "exists; pass --force to overwrite it");
}

void Outputs::folder(const std::string& path, const std::string& option) {
  common(path, option);
  std::error_code ec;
  if (fs::exists(path, ec) && !fs::is_directory(path, ec))
    throw Error(path, "", "exists and is not a folder (" + option + " names the folder the command writes into)");
  const std::string means = extension_means(lower_ext(path));
  if (!fs::exists(path, ec) && !means.empty())
    throw UsageError(option + " " + path + ": this command writes a folder of images there, but the name ends like " +
                     means + " file; give a folder name, e.g. " + fs::path(path).replace_extension("").string() + "/");
  folders_.push_back(path);
}

void Outputs::file_in_folder(const std::string& path) {
  const std::string norm = abs_norm(path);
  for (const auto& in : inputs_)
    if (equivalent_existing(in, path)) throw Error(path, "", "is also an input; mneu never overwrites its inputs");
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw Error(path, "", "is a folder, expected a file name");
  if (!force_ && fs::exists(path, ec)) throw Error(path, "", "exists; pass --force to overwrite it");
  seen_.push_back(norm);
}

void Outputs::create_folders() const {
  auto make = [](const fs::path& d) {
    if (d.empty()) return;
    std::error_code ec;
    fs::create_directories(d, ec);
    if (!fs::is_directory(d, ec)) throw Error(d.string(), "", "cannot create the folder" + (ec ? ": " + ec.message() : ""));
  };
  for (const auto& f : folders_) make(f);
  for (const auto& p : seen_) make(fs::path(p).parent_path());
}

void check_output(const std::string& out, const std::vector<std::string>& inputs, bool force) {
  std::error_code ec;
  for (const auto& in : inputs)
    if (equivalent_existing(in, out)) throw Error(out, "", "is also an input; mneu never overwrites its inputs");
  if (fs::is_directory(out, ec)) throw Error(out, "", "is a directory, expected a file name");
  if (!force && fs::exists(out, ec)) throw Error(out, "", "exists; pass --force to overwrite it");
}

// ---- models ----

bool is_official_checkpoint(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  char magic[2] = {0, 0};
  return f.read(magic, 2) && magic[0] == 'P' && magic[1] == 'K';
}

std::string demo_model_path() {
#if defined(MNEU_DATA_FROM_BIN) && defined(MNEU_DEMO_MODEL_FILE)
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path installed = (exe.parent_path() / MNEU_DATA_FROM_BIN / MNEU_DEMO_MODEL_FILE).lexically_normal();
    if (fs::is_regular_file(installed, ec)) return installed.string();
  }
#endif
#ifdef MNEU_DEMO_MODEL
  std::error_code ec2;
  if (fs::is_regular_file(MNEU_DEMO_MODEL, ec2)) return MNEU_DEMO_MODEL;
#endif
  return "";
}

void note(const Globals& g, const std::string& text) {
  if (!g.quiet) std::fprintf(stderr, "mneu: note: %s\n", text.c_str());
}

// Exists, is a file, and is not something else than a model (a mesh, an image, an array).
void check_model_file(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(path, "", "no such file");
  if (fs::is_directory(path, ec)) throw Error(path, "", "is a folder, expected a model file (.safetensors or NeuS .pth)");
  const std::string kind = file_kind(path);
  if (!kind.empty() && kind.find("model") == std::string::npos && kind.find("checkpoint") == std::string::npos)
    throw Error(path, "", "is " + kind + ", not a model: expected an mneu model (.safetensors) or an official NeuS "
                              "checkpoint (ckpt_NNNNNN.pth)");
}

NeusModel load_model_arg(const std::string& path, std::optional<float> scale) {
  check_model_file(path);
  LoadOptions lo;
  lo.scale = scale;
  return load_model(path, lo);
}

void add_scale_option(CLI::App& sub, std::optional<float>& scale) {
  opt(sub, "--scale", scale,
      "SDF input scale of an official checkpoint (its training config's sdf_network.scale; a .pth does not "
      "store it: 1 if not given). For an mneu file it must match the file")
      .above(0);
}

Eigen::Matrix4d read_scale_mat(const std::string& path_in, const std::string& option) {
  std::error_code ec;
  std::string path = path_in;
  if (fs::is_directory(path, ec)) {
    path = (fs::path(path) / "cameras_sphere.npz").string();
    if (!fs::exists(path, ec))
      throw Error(path_in, "", option + " names a folder without cameras_sphere.npz (expected NeuS's cameras_sphere.npz "
                                        "or the NeuS/IDR case folder holding it)");
  }
  if (!fs::exists(path, ec)) throw Error(path, "", "no such file");
  const std::string kind = file_kind(path);
  if (kind != "an .npz archive")
    throw Error(path, "", "is " + (kind.empty() ? std::string("not a zip of arrays") : kind) + ": " + option +
                              " expects NeuS's cameras_sphere.npz (a zip of .npy arrays holding scale_mat_0) or the case "
                              "folder holding it");
  const auto npz = read_npz(path);
  const auto it = npz.find("scale_mat_0");
  if (it == npz.end()) throw Error(path, "scale_mat_0", "missing (expected NeuS's cameras_sphere.npz)");
  const NpyArray& a = it->second;
  if (!a.is_float() || a.shape != std::vector<std::int64_t>{4, 4})
    throw Error(path, "scale_mat_0", "expected a 4 x 4 float array");
  const std::vector<double> v = a.values_f64();
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[std::size_t(r * 4 + c)];
  if (!m.allFinite() || m.row(3) != Eigen::RowVector4d(0, 0, 0, 1) || std::abs(m.topLeftCorner<3, 3>().determinant()) < 1e-12)
    throw Error(path, "scale_mat_0", "not an invertible affine 4 x 4 matrix");
  return m;
}

bool ModelArg::official() const { return is_official_checkpoint(path); }

NeusModel ModelArg::load(const Globals& g, const std::optional<Eigen::Matrix4d>& dataset_scale_mat,
                         const std::string& dataset) const {
  check_model_file(path);
  LoadOptions lo;
  lo.scale = scale;
  if (!scale_mat.empty()) lo.scale_mat = read_scale_mat(scale_mat);
  std::vector<std::string> notes;  // printed once the model has loaded
  if (official()) {
    if (!lo.scale_mat && dataset_scale_mat) {
      lo.scale_mat = dataset_scale_mat;
      notes.push_back(path + " is an official checkpoint, which stores no scale_mat: taking the dataset's (" + dataset +
                      "); --scale-mat gives another");
    } else if (!lo.scale_mat) {
      notes.push_back(path + " is an official checkpoint, which stores no scale_mat: assuming identity (world = NeuS "
                      "space); --scale-mat CASE/cameras_sphere.npz gives the dataset's world");
    }
    if (!scale)
      notes.push_back(path + " is an official checkpoint, which stores no SDF scale: assuming --scale 1 (the NeuS "
                      "configs' default); give the training config's sdf_network.scale if it differs, e.g. --scale 3");
  }
  NeusModel m = load_model(path, lo);
  for (const auto& n : notes) note(g, n);
  return m;
}

void bind_model(CLI::App& sub, ModelArg& m, const std::string& name, bool required) {
  Opt o = opt(sub, name, m.path, "model file: an mneu .safetensors or an official NeuS checkpoint (ckpt_NNNNNN.pth)");
  if (required) o.required();
  add_scale_option(sub, m.scale);
  opt(sub, "--scale-mat", m.scale_mat,
      "NeuS's cameras_sphere.npz (or its case folder) whose scale_mat_0 maps NeuS space to the world, for an official "
      "checkpoint (a .pth does not store it: identity if not given). For an mneu file it must match the file");
}

}  // namespace mneu::cli
