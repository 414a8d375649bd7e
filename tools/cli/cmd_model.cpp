// mneu import / mneu info: official NeuS checkpoints to mneu model files, and what a model holds.
#include <cstdio>
#include <filesystem>

#include <nlohmann/json.hpp>

#include <mneu/core/error.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/field/model.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"

namespace mneu::cli {
namespace model_cmd {  // named: the CLI is a unity build

namespace fs = std::filesystem;

nlohmann::json matrix_json(const Eigen::Matrix4d& m) {
  nlohmann::json j = nlohmann::json::array();
  for (int r = 0; r < 4; ++r) j.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
  return j;
}

// ---- import ----

struct ImportOpts {
  ModelArg in;
  std::string output;
  bool force = false, json = false;
};

int run_import(const ImportOpts& o, const Globals& g) {
  Outputs outs({o.in.path, o.in.scale_mat}, o.force);
  outs.file(o.output, OutKind::Model);
  check_model_file(o.in.path);
  if (!o.in.official())
    throw Error(o.in.path, "", "is " + file_kind(o.in.path) + ", not an official NeuS checkpoint (a torch.save zip); "
                                   "mneu model files need no import");
  outs.create_folders();
  const double t0 = now_seconds();
  Globals quiet_if_json = g;
  quiet_if_json.quiet = g.quiet || o.json;
  const NeusModel m = o.in.load(quiet_if_json);
  save_model(m, o.output);
  if (o.json) {
    nlohmann::json j{{"input", o.in.path}, {"output", o.output}, {"tensors", m.params().all().size()},
                     {"floats", m.params().count()}, {"scale", m.config().sdf.scale},
                     {"scale_assumed", o.in.scale_assumed()}, {"scale_mat", matrix_json(m.config().scale_mat)},
                     {"scale_mat_assumed", o.in.scale_mat_assumed()}, {"color_order", m.config().color_order},
                     {"background", m.has_background()}, {"seconds", now_seconds() - t0}};
    std::printf("%s\n", j.dump(2).c_str());
    return 0;
  }
  std::printf("imported %s -> %s: %zu tensors, %zu floats, scale %g%s, colour order %s, background %s\n",
              o.in.path.c_str(), o.output.c_str(), m.params().all().size(), m.params().count(), m.config().sdf.scale,
              o.in.scale_assumed() ? " (assumed)" : "", m.config().color_order.c_str(),
              m.has_background() ? "on" : "off");
  return 0;
}

Register reg_import("import", "convert an official NeuS checkpoint (ckpt_NNNNNN.pth) to an mneu model file",
                    [](CLI::App& sub, Globals& g) -> Runner {
                      auto o = std::make_shared<ImportOpts>();
                      bind_model(sub, o->in, "checkpoint");
                      opt(sub, "-o,--output", o->output, "mneu model file to write (.safetensors)").required();
                      flag(sub, "--force", o->force, "overwrite an existing output file");
                      flag(sub, "--json", o->json, "print what was written as one JSON object");
                      examples(sub, {"mneu import exp/case/womask/checkpoints/ckpt_300000.pth --scale-mat data/case "
                                     "-o model.safetensors",
                                     "mneu import ckpt_300000.pth --scale 3 -o model.safetensors   # a config with "
                                     "sdf_network.scale 3.0"});
                      return [o, &g] { return run_import(*o, g); };
                    });

// ---- info ----

struct InfoOpts {
  ModelArg model;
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

nlohmann::json architecture(const NeusModel& m) {
  const ModelConfig& c = m.config();
  nlohmann::json a = {
      {"sdf", {{"linear_layers", c.sdf.n_layers + 1}, {"hidden_layers", c.sdf.n_layers}, {"width", c.sdf.d_hidden},
               {"input_dim", c.sdf.d_in * (1 + 2 * c.sdf.multires)}, {"multires", c.sdf.multires},
               {"skip_in", c.sdf.skip_in}, {"d_out", c.sdf.d_out}, {"d_feature", c.sdf.d_feature()},
               {"scale", c.sdf.scale}, {"activation", "softplus beta 100"}, {"weight_norm", true}}},
      {"color", {{"mode", c.color.mode}, {"linear_layers", c.color.n_layers + 1}, {"hidden_layers", c.color.n_layers},
                 {"width", c.color.d_hidden}, {"input_dim", c.color.in_dim()}, {"multires_view", c.color.multires_view},
                 {"d_out", c.color.d_out}, {"color_order", c.color_order}, {"weight_norm", true}}},
      {"background", {{"enabled", m.has_background()}}},
      {"inv_s", m.inv_s()}};
  if (m.has_background())
    a["background"].update({{"D", c.nerf.D}, {"W", c.nerf.W}, {"skips", c.nerf.skips}, {"multires", c.nerf.multires},
                            {"multires_view", c.nerf.multires_view}, {"input_dim", c.nerf.input_ch()}});
  return a;
}

void print_info_text(const InfoOpts& o, const NeusModel& m, const nlohmann::json& groups, std::size_t total) {
  const ModelConfig& c = m.config();
  const bool official = o.model.official();
  const std::string assumed = " (assumed: a .pth does not store it; --scale gives it)";
  std::printf("model: %s (%s)\n", o.model.path.c_str(), official ? "official NeuS checkpoint" : "mneu model file");
  std::printf("sdf network: %d linear layers (%d hidden x %d), input 3 -> positional encoding multires %d (%d dims), "
              "skip at %s (concat input, / sqrt 2), output %d (sdf + %d feature), scale %g%s, softplus beta 100, weight "
              "norm\n",
              c.sdf.n_layers + 1, c.sdf.n_layers, c.sdf.d_hidden, c.sdf.multires, c.sdf.d_in * (1 + 2 * c.sdf.multires),
              ints(c.sdf.skip_in).c_str(), c.sdf.d_out, c.sdf.d_feature(), c.sdf.scale,
              o.model.scale_assumed() ? assumed.c_str() : "");
  std::printf("colour network (%s): %d linear layers (%d hidden x %d), input %d = point 3 + view encoding %d (multires "
              "%d) + normal 3 + feature %d, output %d (sigmoid), channel order %s%s\n",
              c.color.mode.c_str(), c.color.n_layers + 1, c.color.n_layers, c.color.d_hidden, c.color.in_dim(),
              3 * (1 + 2 * c.color.multires_view), c.color.multires_view, c.color.d_feature, c.color.d_out,
              c.color_order.c_str(), c.color_order == "bgr" ? " (reversed to R, G, B on output)" : "");
  if (m.has_background())
    std::printf("background NeRF: on, %d x %d, skips %s, input [x/r, 1/r] multires %d (%d dims), view multires %d\n",
                c.nerf.D, c.nerf.W, ints(c.nerf.skips).c_str(), c.nerf.multires, c.nerf.input_ch(), c.nerf.multires_view);
  else
    std::printf("background NeRF: off\n");
  std::printf("variance: inv_s = exp(10 variance) = %g\n", double(m.inv_s()));
  const Eigen::Matrix4d& S = c.scale_mat;
  std::printf("scale_mat (NeuS space -> world): scale %g, translation %g %g %g%s\n", S.topLeftCorner<3, 3>().norm() / std::sqrt(3.0),
              S(0, 3), S(1, 3), S(2, 3),
              o.model.scale_mat_assumed() ? " (assumed identity: a .pth does not store it; --scale-mat gives it)" : "");
  std::printf("parameters:\n");
  for (const char* k : {"sdf", "color", "variance", "nerf"})
    std::printf("  %-9s %9zu floats in %zu tensors\n", k, groups[k]["floats"].get<std::size_t>(),
                groups[k]["tensors"].get<std::size_t>());
  std::printf("  %-9s %9zu floats in %zu tensors\n", "total", total, m.params().all().size());
  std::printf("configuration: %s\n", to_json(c).dump().c_str());
}

int run_info(const InfoOpts& o, const Globals& g) {
  Globals silent = g;
  silent.quiet = true;  // what is assumed is part of the output
  const NeusModel m = o.model.load(silent);
  nlohmann::json groups = nlohmann::json::object();
  std::size_t total = 0;
  for (const char* p : {NeusModel::kSdf, NeusModel::kColor, NeusModel::kVariance, NeusModel::kNerf}) {
    const std::string key = std::string(p).substr(0, std::string(p).find('.'));
    const std::size_t n = count_floats(m, p);
    groups[key] = {{"tensors", m.group(p).size()}, {"floats", n}};
    total += n;
  }
  if (!o.json) {
    print_info_text(o, m, groups, total);
    return 0;
  }
  nlohmann::json j;
  j["file"] = o.model.path;
  j["kind"] = o.model.official() ? "neus_checkpoint" : "mneu_model";
  j["architecture"] = architecture(m);
  j["parameters"] = groups;
  j["parameters"]["total"] = {{"tensors", m.params().all().size()}, {"floats", total}};
  j["config"] = to_json(m.config());
  j["assumed"] = {{"scale", o.model.scale_assumed()}, {"scale_mat", o.model.scale_mat_assumed()}};
  std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

Register reg_info("info", "print a model's architecture, parameter counts and configuration",
                  [](CLI::App& sub, Globals& g) -> Runner {
                    auto o = std::make_shared<InfoOpts>();
                    bind_model(sub, o->model);
                    flag(sub, "--json", o->json, "print one JSON object instead of text");
                    examples(sub, {"mneu info model.safetensors", "mneu info ckpt_300000.pth --scale-mat data/case --json"});
                    return [o, &g] { return run_info(*o, g); };
                  });

}  // namespace model_cmd
}  // namespace mneu::cli
