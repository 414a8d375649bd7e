// field/model.cpp: ModelConfig (presets, JSON) and NeusModel (see model.hpp).
#include <mneu/field/model.hpp>

#include <nlohmann/json.hpp>

#include <cmath>
#include <set>

#include <mneu/autodiff/ops.hpp>
#include <mneu/core/error.hpp>
#include <mneu/field/surface_bound.hpp>

namespace mneu {

using nlohmann::json;

// ---- presets -----------------------------------------------------------------------------------

ModelConfig ModelConfig::neus() { return ModelConfig{}; }

ModelConfig ModelConfig::small() {
  ModelConfig c;
  c.sdf.d_hidden = 64;
  c.sdf.n_layers = 4;
  c.sdf.skip_in = {2};
  c.sdf.multires = 6;
  c.sdf.d_out = 65;
  c.color.d_feature = 64;
  c.color.d_hidden = 64;
  c.color.n_layers = 2;
  c.nerf.enabled = false;
  return c;
}

ModelConfig ModelConfig::preset(const std::string& name) {
  if (name == "neus") return neus();
  if (name == "small") return small();
  throw Error("model preset", name, "unknown preset (expected neus or small)");
}

void ModelConfig::check() const {
  sdf.check();
  color.check();
  nerf.check();
  if (color.d_feature != sdf.d_feature())
    throw Error("model config", "color.d_feature",
                std::to_string(color.d_feature) + " differs from the SDF network's feature width " +
                    std::to_string(sdf.d_feature()) + " (sdf.d_out - 1)");
  if (color_order != "rgb" && color_order != "bgr")
    throw Error("model config", "color_order", "'" + color_order + "' (expected rgb or bgr)");
  if (!std::isfinite(variance_init)) throw Error("model config", "variance_init", "not a finite number");
  if (!scale_mat.allFinite()) throw Error("model config", "scale_mat", "not finite");
}

// ---- JSON ----------------------------------------------------------------------------------------

namespace {

// The JSON keys of each config section and the fields they name: one list, read by
// model_config_from_json and written by to_json (Config is const for writing).
template <class Config, class F>
void sdf_fields(Config& s, F&& f) {
  f("d_in", s.d_in), f("d_out", s.d_out), f("d_hidden", s.d_hidden), f("n_layers", s.n_layers);
  f("skip_in", s.skip_in), f("multires", s.multires), f("bias", s.bias), f("scale", s.scale);
  f("geometric_init", s.geometric_init), f("inside_outside", s.inside_outside);
}
template <class Config, class F>
void color_fields(Config& k, F&& f) {
  f("mode", k.mode), f("d_feature", k.d_feature), f("d_in", k.d_in), f("d_out", k.d_out), f("d_hidden", k.d_hidden);
  f("n_layers", k.n_layers), f("multires_view", k.multires_view), f("squeeze_out", k.squeeze_out);
}
template <class Config, class F>
void nerf_fields(Config& n, F&& f) {
  f("enabled", n.enabled), f("D", n.D), f("W", n.W), f("d_in", n.d_in), f("d_in_view", n.d_in_view);
  f("multires", n.multires), f("multires_view", n.multires_view), f("skips", n.skips);
}
template <class Config, class F>
void top_fields(Config& c, F&& f) {
  f("variance_init", c.variance_init), f("color_order", c.color_order), f("scale_mat", c.scale_mat);
}

// Writes one field into a JSON object (a 4 x 4 matrix as an array of rows).
struct JsonWriter {
  json& j;
  template <class T>
  void operator()(const char* key, const T& v) const {
    j[key] = v;
  }
  void operator()(const char* key, const Eigen::Matrix4d& m) const {
    json sm = json::array();
    for (int r = 0; r < 4; ++r) sm.push_back({m(r, 0), m(r, 1), m(r, 2), m(r, 3)});
    j[key] = sm;
  }
};

}  // namespace

json to_json(const ModelConfig& c) {
  json j = json::object(), sdf = json::object(), color = json::object(), nerf = json::object();
  sdf_fields(c.sdf, JsonWriter{sdf});
  color_fields(c.color, JsonWriter{color});
  nerf_fields(c.nerf, JsonWriter{nerf});
  j["sdf"] = sdf;
  j["color"] = color;
  j["nerf"] = nerf;
  top_fields(c, JsonWriter{j});
  return j;
}

namespace {

// Reads the keys of one JSON object into fields, rejecting unknown keys and wrong types.
class ObjectReader {
 public:
  ObjectReader(const json& j, std::string path, const std::string& source) : j_(j), path_(std::move(path)), src_(source) {
    if (!j.is_object()) fail(path_, "expected a JSON object");
  }
  ~ObjectReader() = default;
  [[noreturn]] void fail(const std::string& key, const std::string& what) const { throw Error(src_, key, what); }
  std::string key(const char* k) const { return path_.empty() ? k : path_ + "." + k; }
  const json* find(const char* k) {
    seen_.insert(k);
    auto it = j_.find(k);
    return it == j_.end() ? nullptr : &*it;
  }
  void get(const char* k, int& v) {
    if (const json* x = find(k)) {
      if (!x->is_number_integer()) fail(key(k), "expected an integer, found " + x->dump());
      const auto i = x->get<std::int64_t>();
      if (i < -1000000 || i > 1000000) fail(key(k), "integer out of range: " + x->dump());
      v = int(i);
    }
  }
  void get(const char* k, float& v) {
    if (const json* x = find(k)) {
      if (!x->is_number()) fail(key(k), "expected a number, found " + x->dump());
      v = float(x->get<double>());
    }
  }
  void get(const char* k, bool& v) {
    if (const json* x = find(k)) {
      if (!x->is_boolean()) fail(key(k), "expected true or false, found " + x->dump());
      v = x->get<bool>();
    }
  }
  void get(const char* k, std::string& v) {
    if (const json* x = find(k)) {
      if (!x->is_string()) fail(key(k), "expected a string, found " + x->dump());
      v = x->get<std::string>();
    }
  }
  void get(const char* k, std::vector<int>& v) {
    if (const json* x = find(k)) {
      if (!x->is_array()) fail(key(k), "expected an array of integers, found " + x->dump());
      v.clear();
      for (const auto& e : *x) {
        if (!e.is_number_integer()) fail(key(k), "expected an array of integers, found " + x->dump());
        v.push_back(int(e.get<std::int64_t>()));
      }
    }
  }
  void get(const char* k, Eigen::Matrix4d& m) {
    if (const json* x = find(k)) {
      bool ok = x->is_array() && x->size() == 4;
      for (std::size_t r = 0; ok && r < 4; ++r) {
        const json& row = (*x)[r];
        ok = row.is_array() && row.size() == 4;
        for (std::size_t c = 0; ok && c < 4; ++c) {
          ok = row[c].is_number();
          if (ok) m(Eigen::Index(r), Eigen::Index(c)) = row[c].get<double>();
        }
      }
      if (!ok) fail(key(k), "expected a 4 x 4 array of numbers");
    }
  }
  const json& sub(const char* k) {
    const json* x = find(k);
    static const json empty = json::object();
    return x ? *x : empty;
  }
  void finish() const {
    for (auto it = j_.begin(); it != j_.end(); ++it)
      if (!seen_.count(it.key())) fail(key(it.key().c_str()), "unknown key");
  }

 private:
  const json& j_;
  std::string path_;
  const std::string& src_;
  std::set<std::string> seen_;
};

}  // namespace

ModelConfig model_config_from_json(const json& j, const std::string& source) {
  ModelConfig c;
  ObjectReader top(j, "", source);
  const auto section = [&](const char* name, auto& cfg, auto fields) {
    ObjectReader r(top.sub(name), name, source);
    fields(cfg, [&r](const char* key, auto& field) { r.get(key, field); });
    r.finish();
  };
  section("sdf", c.sdf, [](SdfConfig& s, auto&& f) { sdf_fields(s, f); });
  section("color", c.color, [](ColorConfig& k, auto&& f) { color_fields(k, f); });
  section("nerf", c.nerf, [](NerfConfig& n, auto&& f) { nerf_fields(n, f); });
  top_fields(c, [&top](const char* key, auto& field) { top.get(key, field); });
  top.finish();
  try {
    c.check();
  } catch (const Error& e) {
    throw Error(source, e.where, e.detail);
  }
  return c;
}

std::string model_config_to_string(const ModelConfig& cfg) { return to_json(cfg).dump(); }

ModelConfig model_config_from_string(const std::string& text, const std::string& source) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {
    throw Error(source, "", std::string("model config is not valid JSON: ") + e.what());
  }
  return model_config_from_json(j, source);
}

// ---- the model -----------------------------------------------------------------------------------

namespace {
ModelConfig checked(ModelConfig c) {
  c.check();
  return c;
}
}  // namespace

NeusModel::NeusModel(ModelConfig cfg, NoInit)
    : cfg_(checked(std::move(cfg))),
      sdf_(cfg_.sdf, params_, kSdf),
      variance_(params_.add(kVariance, Tensorf::Zero(1, 1))),
      color_(cfg_.color, params_, kColor),
      bound_cache_(std::make_shared<SurfaceBoundCache>()) {
  if (cfg_.nerf.enabled) nerf_.emplace(cfg_.nerf, params_, kNerf);
}

NeusModel::NeusModel(ModelConfig cfg, std::uint64_t seed) : NeusModel(std::move(cfg), NoInit{}) {
  sdf_.init(seed);
  variance_.mutable_value()(0, 0) = cfg_.variance_init;
  color_.init(seed);
  if (nerf_) nerf_->init(seed);
}

NeusModel NeusModel::clone() const {
  NeusModel m(cfg_, NoInit{});
  const auto& src = params_.all();
  const auto& dst = m.params_.all();
  for (std::size_t i = 0; i < src.size(); ++i) {
    dst[i].node->value = src[i].value();
    dst[i].node->requires_grad = src[i].node->requires_grad;
  }
  return m;
}

const NerfBackground& NeusModel::background() const {
  if (!nerf_) throw Error("model", "nerf", "this model has no background network");
  return *nerf_;
}

Tensorf NeusModel::to_rgb(Tensorf c) const {
  if (cfg_.color_order == "bgr") c.col(0).swap(c.col(2));
  return c;
}

ad::Var<float> NeusModel::to_rgb(const ad::Var<float>& c) const {
  if (cfg_.color_order != "bgr") return c;
  return ad::concat_cols(std::vector<ad::Var<float>>{ad::slice_cols(c, 2, 1), ad::slice_cols(c, 1, 1), ad::slice_cols(c, 0, 1)});
}

SdfValues NeusModel::sdf_infer(const Tensorf& points, bool with_gradient, bool with_feature) const {
  SdfValues v;
  sdf_.infer(points, &v.sdf, with_gradient ? &v.gradient : nullptr, with_feature ? &v.feature : nullptr);
  return v;
}

Tensorf NeusModel::color_infer(const Tensorf& points, const Tensorf& normals, const Tensorf& view_dirs,
                               const Tensorf& features) const {
  return to_rgb(color_.infer(points, normals, view_dirs, features));
}

BackgroundValues NeusModel::background_infer(const Tensorf& points, const Tensorf& dirs) const {
  BackgroundValues v;
  background().infer(points, dirs, &v.alpha, &v.rgb);
  v.rgb = to_rgb(std::move(v.rgb));
  return v;
}

float NeusModel::inv_s() const { return std::exp(10.f * variance_.value()(0, 0)); }

SdfOutput NeusModel::sdf_forward(const ad::Var<float>& points, bool with_gradient, bool with_feature) const {
  return sdf_.forward(points, with_gradient, with_feature);
}

ad::Var<float> NeusModel::color_forward(const ad::Var<float>& points, const ad::Var<float>& normals,
                                        const ad::Var<float>& view_dirs, const ad::Var<float>& features) const {
  return to_rgb(color_.forward(points, normals, view_dirs, features));
}

NerfOutput NeusModel::background_forward(const Tensorf& points, const Tensorf& dirs) const {
  NerfOutput o = background().forward(points, dirs);
  o.rgb = to_rgb(o.rgb);
  return o;
}

ad::Var<float> NeusModel::inv_s_forward() const { return ad::exp(ad::scale(variance_, 10.f)); }

}  // namespace mneu
