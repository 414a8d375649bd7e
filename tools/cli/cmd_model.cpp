// mneu import / mneu info: official NeuS checkpoints to mneu model files, and what a model holds.
//
// Also the file rules every model command shares (declared again in cmd_render.cpp): a model argument
// may be an mneu .safetensors or an official ckpt_NNNNNN.pth; outputs never overwrite an input and never
// an existing file without --force; every file is written atomically by the library's writers.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <mneu/core/error.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/model.hpp>
#include "common.hpp"
#include "io_util.hpp"

namespace mneu::cli {

namespace fs = std::filesystem;

// ---- shared with cmd_render.cpp ----

bool is_official_checkpoint(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  char magic[2] = {0, 0};
  return f.read(magic, 2) && magic[0] == 'P' && magic[1] == 'K';
}

NeusModel load_model_arg(const std::string& path, std::optional<float> scale) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(path, "", "no such file");
  if (fs::is_directory(path, ec)) throw Error(path, "", "is a directory, expected a model file");
  LoadOptions lo;
  lo.scale = scale;
  return load_model(path, lo);
}

void add_scale_option(CLI::App& sub, std::optional<float>& scale) {
  sub.add_option("--scale", scale,
                 "SDF input scale of an official checkpoint (not stored in .pth files; 1.0 if not given; "
                 "NeuS configs with scale 3.0 need --scale 3). For an mneu file it must match the file")
      ->check(CLI::PositiveNumber);
}

namespace model_cmd {  // named: the CLI is a unity build

// ---- import ----

struct ImportOpts {
  std::string input, output, scale_mat_npz;
  std::optional<float> scale;
  bool force = false;
};

Eigen::Matrix4d read_scale_mat(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(path, "", "no such file");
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

int run_import(const ImportOpts& o, const Globals& g) {
  std::error_code ec;
  if (!fs::exists(o.input, ec)) throw Error(o.input, "", "no such file");
  if (!is_official_checkpoint(o.input))
    throw Error(o.input, "", "not an official NeuS checkpoint (a torch.save zip); mneu model files need no import");
  std::vector<std::string> inputs{o.input};
  if (!o.scale_mat_npz.empty()) inputs.push_back(o.scale_mat_npz);
  check_output(o.output, inputs, o.force);
  LoadOptions lo;
  lo.scale = o.scale;
  if (!o.scale_mat_npz.empty()) lo.scale_mat = read_scale_mat(o.scale_mat_npz);
  const NeusModel m = import_neus_checkpoint(o.input, lo);
  save_model(m, o.output);
  std::printf("imported %s -> %s: %zu tensors, %zu floats, scale %g, colour order %s, background %s\n",
                o.input.c_str(), o.output.c_str(), m.params().all().size(), m.params().count(), m.config().sdf.scale,
                m.config().color_order.c_str(), m.has_background() ? "on" : "off");
  return 0;
}

Register reg_import("import", "convert an official NeuS checkpoint (ckpt_NNNNNN.pth) to an mneu model file",
                    [](CLI::App& sub, Globals& g) -> Runner {
                      auto o = std::make_shared<ImportOpts>();
                      sub.add_option("checkpoint", o->input, "official NeuS checkpoint (.pth written by torch.save)")
                          ->required();
                      sub.add_option("-o,--output", o->output, "mneu model file to write (.safetensors)")->required();
                      sub.add_option("--scale", o->scale,
                                     "the SDF network's input scale from the training config (1.0 if not given)")
                          ->check(CLI::PositiveNumber);
                      sub.add_option("--scale-mat", o->scale_mat_npz,
                                     "cameras_sphere.npz whose scale_mat_0 maps NeuS space to the world (identity if "
                                     "not given)");
                      sub.add_flag("--force", o->force, "overwrite an existing output file");
                      return [o, &g] { return run_import(*o, g); };
                    });

// ---- info ----

struct InfoOpts {
  std::string model;
  std::optional<float> scale;
  bool json = false;
};

std::size_t count_floats(const NeusModel& m, const char* prefix) {
  std::size_t n = 0;
  for (const auto& p : m.group(prefix)) n += std::size_t(p.value().size());
  return n;
}

std::string ints(const std::vector<int>& v) {
  std::string s = "[";
  for (std::size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + "]";
}

int run_info(const InfoOpts& o) {
  const NeusModel m = load_model_arg(o.model, o.scale);
  const ModelConfig& c = m.config();
  const bool official = is_official_checkpoint(o.model);
  const int sdf_enc = c.sdf.d_in * (1 + 2 * c.sdf.multires);
  const int view_enc = 3 * (1 + 2 * c.color.multires_view);
  nlohmann::json groups = nlohmann::json::object();
  std::size_t total = 0;
  for (const char* p : {NeusModel::kSdf, NeusModel::kColor, NeusModel::kVariance, NeusModel::kNerf}) {
    const std::string key = std::string(p).substr(0, std::string(p).find('.'));
    const std::size_t n = count_floats(m, p);
    groups[key] = {{"tensors", m.group(p).size()}, {"floats", n}};
    total += n;
  }
  if (o.json) {
    nlohmann::json j;
    j["file"] = o.model;
    j["kind"] = official ? "neus_checkpoint" : "mneu_model";
    j["architecture"] = {
        {"sdf", {{"linear_layers", c.sdf.n_layers + 1}, {"hidden_layers", c.sdf.n_layers}, {"width", c.sdf.d_hidden},
                 {"input_dim", sdf_enc}, {"multires", c.sdf.multires}, {"skip_in", c.sdf.skip_in},
                 {"d_out", c.sdf.d_out}, {"d_feature", c.sdf.d_feature()}, {"scale", c.sdf.scale},
                 {"activation", "softplus beta 100"}, {"weight_norm", true}}},
        {"color", {{"mode", c.color.mode}, {"linear_layers", c.color.n_layers + 1}, {"hidden_layers", c.color.n_layers},
                   {"width", c.color.d_hidden}, {"input_dim", c.color.in_dim()}, {"multires_view", c.color.multires_view},
                   {"d_out", c.color.d_out}, {"color_order", c.color_order}, {"weight_norm", true}}},
        {"background", {{"enabled", m.has_background()}}},
        {"inv_s", m.inv_s()}};
    if (m.has_background())
      j["architecture"]["background"].update({{"D", c.nerf.D}, {"W", c.nerf.W}, {"skips", c.nerf.skips},
                                              {"multires", c.nerf.multires}, {"multires_view", c.nerf.multires_view},
                                              {"input_dim", c.nerf.input_ch()}});
    j["parameters"] = groups;
    j["parameters"]["total"] = {{"tensors", m.params().all().size()}, {"floats", total}};
    j["config"] = to_json(c);
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
  }
  std::printf("model: %s (%s)\n", o.model.c_str(), official ? "official NeuS checkpoint" : "mneu model file");
  std::printf("sdf network: %d linear layers (%d hidden x %d), input 3 -> positional encoding multires %d (%d dims), "
              "skip at %s (concat input, / sqrt 2), output %d (sdf + %d feature), scale %g, softplus beta 100, weight norm\n",
              c.sdf.n_layers + 1, c.sdf.n_layers, c.sdf.d_hidden, c.sdf.multires, sdf_enc, ints(c.sdf.skip_in).c_str(),
              c.sdf.d_out, c.sdf.d_feature(), c.sdf.scale);
  std::printf("colour network (%s): %d linear layers (%d hidden x %d), input %d = point 3 + view encoding %d (multires "
              "%d) + normal 3 + feature %d, output %d (sigmoid), channel order %s%s\n",
              c.color.mode.c_str(), c.color.n_layers + 1, c.color.n_layers, c.color.d_hidden, c.color.in_dim(), view_enc,
              c.color.multires_view, c.color.d_feature, c.color.d_out, c.color_order.c_str(),
              c.color_order == "bgr" ? " (reversed to R, G, B on output)" : "");
  if (m.has_background())
    std::printf("background NeRF: on, %d x %d, skips %s, input [x/r, 1/r] multires %d (%d dims), view multires %d\n",
                c.nerf.D, c.nerf.W, ints(c.nerf.skips).c_str(), c.nerf.multires, c.nerf.input_ch(), c.nerf.multires_view);
  else
    std::printf("background NeRF: off\n");
  std::printf("variance: inv_s = exp(10 variance) = %g\n", double(m.inv_s()));
  std::printf("parameters:\n");
  for (const char* k : {"sdf", "color", "variance", "nerf"})
    std::printf("  %-9s %9zu floats in %zu tensors\n", k, groups[k]["floats"].get<std::size_t>(),
                groups[k]["tensors"].get<std::size_t>());
  std::printf("  %-9s %9zu floats in %zu tensors\n", "total", total, m.params().all().size());
  std::printf("configuration: %s\n", to_json(c).dump().c_str());
  return 0;
}

Register reg_info("info", "print a model's architecture, parameter counts and configuration",
                  [](CLI::App& sub, Globals&) -> Runner {
                    auto o = std::make_shared<InfoOpts>();
                    sub.add_option("model", o->model, "model file (.safetensors, or an official .pth)")->required();
                    add_scale_option(sub, o->scale);
                    sub.add_flag("--json", o->json, "print one JSON object instead of text");
                    return [o] { return run_info(*o); };
                  });

}  // namespace model_cmd
}  // namespace mneu::cli
