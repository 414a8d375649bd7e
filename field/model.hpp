#pragma once
// field/model.hpp: a NeuS model, the object the rest of mneu holds: configuration, named parameters,
// the SDF, colour and background networks and the single variance; and its files.
//
// Parameter names (ParamStore, model files, optimizer groups):
//   sdf.lin{k}.bias|weight_g|weight_v     SDF network (sdf_network.hpp)
//   variance                              inv_s = exp(10 variance) (init 0.3)
//   color.lin{k}.bias|weight_g|weight_v   colour network (color_network.hpp)
//   nerf.pts_linears.{j}.weight|bias, nerf.views_linears.0.*, nerf.feature_linear.*,
//   nerf.alpha_linear.*, nerf.rgb_linear.*  background NeRF (nerf_background.hpp), if enabled
// Points, directions and normals are in NeuS space (object inside the unit sphere; scale_mat maps
// to world). Colours at this boundary are always R, G, B display values in [0,1] (see color_order).
//
// Presets:
//   neus  (ModelConfig::neus())  the reference: SDF 8 x 256, skip 4, multires 6, d_out 257; colour
//         4 x 256, multires_view 4; background NeRF 8 x 256, multires 10/4, skip 4. 67 tensors,
//         1.41 M floats.
//   small (ModelConfig::small()) for 2 CPU cores, minutes of training: SDF 4 x 64, skip 2,
//         multires 6, feature 64 (d_out 65); colour 2 x 64, multires_view 4; no background.
//         27.8 k floats; 26.9 k multiply-adds per sample (SDF + colour) against 796 k for neus (30x).
#include <nlohmann/json_fwd.hpp>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <Eigen/Core>

#include <mneu/autodiff/params.hpp>
#include <mneu/field/color_network.hpp>
#include <mneu/field/nerf_background.hpp>
#include <mneu/field/sdf_network.hpp>

namespace mneu {

struct SurfaceBoundCache;  // field/surface_bound.hpp

struct ModelConfig {
  SdfConfig sdf;
  ColorConfig color;
  NerfConfig nerf;
  float variance_init = 0.3f;
  // Channel order of the colour and background networks' outputs: "rgb" (models trained by mneu) or
  // "bgr" (official NeuS checkpoints: NeuS reads its images with OpenCV, NEUS.md).
  std::string color_order = "rgb";
  // NeuS space -> world (the dataset's scale_mat); identity by default.
  Eigen::Matrix4d scale_mat = Eigen::Matrix4d::Identity();

  static ModelConfig neus();
  static ModelConfig small();
  static ModelConfig preset(const std::string& name);  // "neus" | "small"; throws Error otherwise
  void check() const;  // consistency (colour d_feature = sdf d_out - 1, ...); throws Error
};

// JSON with the reference's config names: {"sdf": {"d_out": 257, "skip_in": [4], ...}, "color": {...},
// "nerf": {"enabled": true, "D": 8, ...}, "variance_init": 0.3, "color_order": "rgb",
// "scale_mat": [[4 numbers] x 4]}. Reading rejects unknown keys and wrong types (Error naming
// `source` and the key); a missing key keeps its default. Floats round-trip exactly.
nlohmann::json to_json(const ModelConfig& cfg);
ModelConfig model_config_from_json(const nlohmann::json& j, const std::string& source);
std::string model_config_to_string(const ModelConfig& cfg);  // to_json(cfg).dump()
ModelConfig model_config_from_string(const std::string& text, const std::string& source);

// Values of one inference query (empty where not asked for).
struct SdfValues {
  Tensorf sdf;       // N x 1
  Tensorf gradient;  // N x 3, grad_x sdf
  Tensorf feature;   // N x d_feature
};
struct BackgroundValues {
  Tensorf alpha;  // N x 1, raw: density = softplus(alpha)
  Tensorf rgb;    // N x 3, R, G, B
};

class NeusModel {
 public:
  struct NoInit {};
  // All parameters initialised deterministically from (seed, name): geometric init for the SDF
  // network, PyTorch's defaults for the others, variance = variance_init.
  NeusModel(ModelConfig cfg, std::uint64_t seed);
  // Parameters registered with zero values (for loaders, which fill them).
  NeusModel(ModelConfig cfg, NoInit);
  NeusModel(NeusModel&&) = default;
  NeusModel& operator=(NeusModel&&) = default;
  NeusModel(const NeusModel&) = delete;  // copies would share parameter nodes; use clone()
  NeusModel& operator=(const NeusModel&) = delete;
  NeusModel clone() const;  // a deep copy (new parameter nodes, same values)

  const ModelConfig& config() const { return cfg_; }
  ad::ParamStore<float>& params() { return params_; }
  const ad::ParamStore<float>& params() const { return params_; }
  // Parameter groups by prefix ("sdf.", "color.", "variance", "nerf.").
  std::vector<ad::Var<float>> group(const std::string& prefix) const { return params_.with_prefix(prefix); }
  static constexpr const char* kSdf = "sdf.";
  static constexpr const char* kColor = "color.";
  static constexpr const char* kVariance = "variance";
  static constexpr const char* kNerf = "nerf.";

  const SdfNetwork& sdf_network() const { return sdf_; }
  const ColorNetwork& color_network() const { return color_; }
  bool has_background() const { return nerf_.has_value(); }
  const NerfBackground& background() const;  // throws Error if the model has none

  // ---- inference (no tape; chunked, parallel, bit-identical for any thread count) ----
  // points N x 3. Only the parts asked for are computed.
  SdfValues sdf_infer(const Tensorf& points, bool with_gradient = true, bool with_feature = true) const;
  // N x 3 R, G, B in [0,1]; normals = the SDF gradient (unnormalised), view_dirs = ray directions.
  Tensorf color_infer(const Tensorf& points, const Tensorf& normals, const Tensorf& view_dirs,
                      const Tensorf& features) const;
  BackgroundValues background_infer(const Tensorf& points, const Tensorf& dirs) const;
  // exp(10 variance), not clipped (the renderer clips to [1e-6, 1e6] as renderer.py does).
  float inv_s() const;

  // ---- training (tape) ----
  // with_feature = false: sdf (and gradient) only, the last layer cut to its sdf row (SdfNetwork::forward).
  SdfOutput sdf_forward(const ad::Var<float>& points, bool with_gradient, bool with_feature = true) const;
  // R, G, B; gradients reach the colour network, and the SDF network through normals and features.
  ad::Var<float> color_forward(const ad::Var<float>& points, const ad::Var<float>& normals,
                               const ad::Var<float>& view_dirs, const ad::Var<float>& features) const;
  NerfOutput background_forward(const Tensorf& points, const Tensorf& dirs) const;  // rgb in R, G, B
  ad::Var<float> inv_s_forward() const;  // 1 x 1, exp(10 variance)
  const ad::Var<float>& variance() const { return variance_; }

  // Data derived from the parameters and reused across calls (the accelerated sampler's surface
  // bound, field/surface_bound.hpp: cached_bound). It never changes a result, only when it is computed.
  SurfaceBoundCache& bound_cache() const { return *bound_cache_; }

 private:
  // The one place where channel order is decided: a "bgr" network's outputs are reversed to R, G, B.
  Tensorf to_rgb(Tensorf c) const;
  ad::Var<float> to_rgb(const ad::Var<float>& c) const;

  ModelConfig cfg_;
  ad::ParamStore<float> params_;  // declared before the networks: they register in it
  SdfNetwork sdf_;
  ad::Var<float> variance_;
  ColorNetwork color_;
  std::optional<NerfBackground> nerf_;
  std::shared_ptr<SurfaceBoundCache> bound_cache_;  // carried by moves; a clone gets its own
};

// ---- model files (model_io.cpp) ----

// mneu's model file: safetensors with metadata {"format": "mneu-model-1", "mneu_config": <JSON>},
// one F32 tensor per parameter under its name, shaped naturally: weight_v / weight [out, in],
// weight_g [out, 1], bias [out], variance [] (0-dim). Written atomically.
void save_model(const NeusModel& model, const std::string& path);

struct LoadOptions {
  // Only for official checkpoints, which hold neither: the SDF network's scale (1.0 unless the
  // training config said otherwise, e.g. 3.0) and the dataset's scale_mat. Given for an mneu file,
  // they must agree with the file's config (Error otherwise).
  std::optional<float> scale;
  std::optional<Eigen::Matrix4d> scale_mat;
};

// Reads either kind of model file, told apart by content: a zip ("PK") is an official NeuS checkpoint
// (ckpt_NNNNNN.pth written by torch.save), anything else must be an mneu safetensors file.
// Checks every tensor: expected names present, no unexpected ones, shapes and dtypes as the config
// implies; each Error names the file, the tensor, what was expected and what was found.
NeusModel load_model(const std::string& path, const LoadOptions& opt = {});

// An official checkpoint: sdf_network_fine.* -> sdf.*, color_network_fine.* -> color.*,
// variance_network_fine.variance -> variance, nerf.* -> nerf.* (background off if the checkpoint has
// none). The architecture is read from the shapes (see infer_checkpoint_config); color_order = "bgr".
NeusModel import_neus_checkpoint(const std::string& path, const LoadOptions& opt = {});
NeusModel import_neus_checkpoint_bytes(std::string bytes, const std::string& name, const LoadOptions& opt = {});

// File shape of a parameter as stored (bias -> [out], variance -> [], others -> [rows, cols]).
std::vector<std::int64_t> file_shape(const std::string& name, const Tensorf& value);

}  // namespace mneu
