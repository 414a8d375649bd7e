// field/model_io.cpp: mneu's model files (safetensors) and official NeuS checkpoints (see model.hpp).
#include <algorithm>
#include <cstring>
#include <map>
#include <sstream>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/safetensors.hpp>
#include <mneu/core/torch_checkpoint.hpp>
#include <mneu/field/model.hpp>

namespace mneu {

namespace {

constexpr const char* kFormat = "mneu-model-1";

// One tensor as found in a file, under the name the file uses.
struct Source {
  std::string file_name;
  std::string dtype;
  std::vector<std::int64_t> shape;
  const char* bytes = nullptr;  // numel * 4 bytes of little-endian float32 when dtype is F32
};

std::string shape_str(const std::vector<std::int64_t>& s) {
  std::string r = "[";
  for (std::size_t i = 0; i < s.size(); ++i) r += (i ? ", " : "") + std::to_string(s[i]);
  return r + "]";
}

std::string join(const std::vector<std::string>& v, std::size_t max_items = 12) {
  std::string r;
  for (std::size_t i = 0; i < v.size() && i < max_items; ++i) r += (i ? ", " : "") + v[i];
  if (v.size() > max_items) r += ", ... (" + std::to_string(v.size()) + " in all)";
  return r;
}

// Fills every parameter of m from src (keyed by mneu name), after checking that the names match
// exactly and that dtypes and shapes are what m's config implies. file_name_of maps an mneu name to
// the file's name for messages about missing tensors.
template <class NameFn>
void fill_params(NeusModel& m, const std::map<std::string, Source>& src, const std::string& file, NameFn file_name_of) {
  std::vector<std::string> missing, missing_desc, extra;
  for (const auto& p : m.params().all())
    if (!src.count(p.name())) {
      missing.push_back(file_name_of(p.name()));
      missing_desc.push_back(missing.back() + " F32 " + shape_str(file_shape(p.name(), p.value())));
    }
  for (const auto& [name, s] : src)
    if (!m.params().contains(name)) extra.push_back(s.file_name);
  if (!missing.empty() || !extra.empty()) {
    std::string d;
    if (!missing.empty()) d += "missing tensor" + std::string(missing.size() > 1 ? "s " : " ") + join(missing_desc);
    if (!extra.empty())
      d += std::string(d.empty() ? "" : "; ") + "unexpected tensor" + (extra.size() > 1 ? "s " : " ") + join(extra) +
           " (not part of this architecture)";
    throw Error(file, missing.empty() ? extra[0] : missing[0], d);
  }
  for (const auto& p : m.params().all()) {
    const Source& s = src.at(p.name());
    const auto want = file_shape(p.name(), p.value());
    if (s.dtype != "F32") throw Error(file, s.file_name, "dtype " + s.dtype + ", expected F32 " + shape_str(want));
    if (s.shape != want)
      throw Error(file, s.file_name, "shape " + shape_str(s.shape) + ", expected " + shape_str(want) + " (from the config)");
    std::memcpy(p.node->value.data(), s.bytes, std::size_t(p.value().size()) * sizeof(float));
  }
}

NeusModel load_mneu(const SafeTensors& st, const std::string& path, const LoadOptions& opt) {
  auto f = st.metadata.find("format");
  if (f == st.metadata.end())
    throw Error(path, "__metadata__.format", "missing: not an mneu model file (expected format \"" + std::string(kFormat) + "\")");
  if (f->second != kFormat)
    throw Error(path, "__metadata__.format", "\"" + f->second + "\", expected \"" + kFormat + "\"");
  auto c = st.metadata.find("mneu_config");
  if (c == st.metadata.end()) throw Error(path, "__metadata__.mneu_config", "missing (the model's configuration)");
  ModelConfig cfg;
  try {
    cfg = model_config_from_string(c->second, path);
  } catch (const Error& e) {
    throw Error(path, "__metadata__.mneu_config" + (e.where.empty() ? "" : "." + e.where), e.detail);
  }
  if (opt.scale && *opt.scale != cfg.sdf.scale)
    throw Error(path, "sdf.scale", "the model's config has scale " + std::to_string(cfg.sdf.scale) + ", but " +
                                       std::to_string(*opt.scale) + " was asked for");
  if (opt.scale_mat && *opt.scale_mat != cfg.scale_mat)
    throw Error(path, "scale_mat", "the model's config has a different scale_mat than the one given");
  NeusModel m(cfg, NeusModel::NoInit{});
  std::map<std::string, Source> src;
  for (const auto& [name, t] : st.tensors) src[name] = Source{name, t.dtype, t.shape, t.bytes.data()};
  fill_params(m, src, path, [](const std::string& n) { return n; });
  return m;
}

// ---- official checkpoints -------------------------------------------------------------------------

struct CkptView {
  const TorchCheckpoint& tc;
  const std::string& file;

  const TorchTensor* find(const std::string& key) const {
    auto it = tc.tensors.find(key);
    return it == tc.tensors.end() ? nullptr : &it->second;
  }
  bool has_prefix(const std::string& prefix) const {
    auto it = tc.tensors.lower_bound(prefix);
    return it != tc.tensors.end() && it->first.compare(0, prefix.size(), prefix) == 0;
  }
  // A 2-D tensor's shape; Error if absent or not 2-D.
  std::pair<std::int64_t, std::int64_t> matrix(const std::string& key) const {
    const TorchTensor* t = find(key);
    if (!t) throw Error(file, key, "missing tensor");
    if (t->shape.size() != 2) throw Error(file, key, "shape " + shape_str(t->shape) + ", expected 2 dimensions [out, in]");
    return {t->shape[0], t->shape[1]};
  }
  // Number of consecutive layers key(0), key(1), ... present.
  template <class KeyFn>
  int count(KeyFn key) const {
    int k = 0;
    while (find(key(k))) ++k;
    return k;
  }
  [[noreturn]] void fail(const std::string& key, const std::string& what) const { throw Error(file, key, what); }
};

// m such that width = d (1 + 2 m), or -1.
int multires_of(std::int64_t width, int d) {
  if (width < d || width % d != 0 || (width / d - 1) % 2 != 0) return -1;
  return int((width / d - 1) / 2);
}

std::string top_keys_str(const TorchCheckpoint& tc) {
  std::vector<std::string> k;
  for (const auto& s : tc.top_keys) k.push_back("'" + s + "'");
  return k.empty() ? "none" : join(k);
}

// SDF network: lin0..lin{K-1}; in-width of lin0 gives multires; a layer whose in-width exceeds
// the previous layer's out-width by lin0's in-width is a skip layer; d_hidden = out-width of a layer
// before a non-skip layer (= out-width + encoding before a skip layer).
void infer_sdf_config(const CkptView& v, SdfConfig& s) {
  const std::string sp = "sdf_network_fine.";
  auto sv = [&](int k) { return sp + "lin" + std::to_string(k) + ".weight_v"; };
  const int K = v.count(sv);
  if (K == 0)
    v.fail(sv(0), v.find(sp + "lin0.weight") ? "missing: the SDF network has no weight norm (lin0.weight), which mneu does not support"
                                             : "missing: not a NeuS SDF network");
  if (K < 2) v.fail(sv(1), "missing: a NeuS SDF network has at least 2 layers");
  const auto [o0, in0] = v.matrix(sv(0));
  s.multires = multires_of(in0, 3);
  if (s.multires < 0) v.fail(sv(0), "input width " + std::to_string(in0) + " is not 3 (1 + 2 multires)");
  s.n_layers = K - 1;
  s.skip_in.clear();
  std::vector<std::int64_t> rows{o0};
  for (int l = 1; l < K; ++l) {
    const auto [o, in] = v.matrix(sv(l));
    if (in == rows.back() + in0)
      s.skip_in.push_back(l);
    else if (in != rows.back())
      v.fail(sv(l), "input width " + std::to_string(in) + " fits neither a plain layer (" + std::to_string(rows.back()) +
                        ", lin" + std::to_string(l - 1) + "'s output) nor a skip layer (" +
                        std::to_string(rows.back() + in0) + ")");
    rows.push_back(o);
  }
  s.d_out = int(rows.back());
  for (int l = 0; l + 1 < K; ++l) {
    const bool next_skip = std::find(s.skip_in.begin(), s.skip_in.end(), l + 1) != s.skip_in.end();
    const std::int64_t h = rows[l] + (next_skip ? in0 : 0);
    if (l == 0) s.d_hidden = int(h);
    if (h != s.d_hidden)
      v.fail(sv(l), "output width " + std::to_string(rows[l]) + " implies hidden width " + std::to_string(h) +
                        ", but lin0 implies " + std::to_string(s.d_hidden));
  }
}

// Colour network: lin0 in-width = 9 + d_feature + 3 (1 + 2 multires_view) - 3.
void infer_color_config(const CkptView& v, int d_feature, ColorConfig& c) {
  const std::string cp = "color_network_fine.";
  auto cv = [&](int k) { return cp + "lin" + std::to_string(k) + ".weight_v"; };
  const int Kc = v.count(cv);
  if (Kc == 0) v.fail(cv(0), "missing: not a NeuS colour network");
  c.d_feature = d_feature;
  const auto [c0, cin0] = v.matrix(cv(0));
  c.multires_view = multires_of(cin0 - 6 - c.d_feature, 3);
  if (c.multires_view < 0)
    v.fail(cv(0), "input width " + std::to_string(cin0) + " is not 9 + d_feature (" + std::to_string(c.d_feature) +
                      ") + 3 * 2 * multires_view (mode idr)");
  c.n_layers = Kc - 1;
  c.d_hidden = Kc > 1 ? int(c0) : 256;
  c.d_out = int(v.matrix(cv(Kc - 1)).first);
}

// Background NeRF: pts_linears.0 in-width = 4 (1 + 2 multires); a layer whose in-width is W + that
// follows a skip; views_linears.0 in-width = W + 3 (1 + 2 multires_view).
void infer_nerf_config(const CkptView& v, NerfConfig& n) {
  n.enabled = v.has_prefix("nerf.");
  if (n.enabled) {
    auto pw = [&](int j) { return "nerf.pts_linears." + std::to_string(j) + ".weight"; };
    n.D = v.count(pw);
    if (n.D == 0) v.fail(pw(0), "missing: the checkpoint's nerf is not NeuS's background NeRF");
    const auto [W, ic] = v.matrix(pw(0));
    n.W = int(W);
    n.multires = multires_of(ic, 4);
    if (n.multires < 0) v.fail(pw(0), "input width " + std::to_string(ic) + " is not 4 (1 + 2 multires)");
    n.skips.clear();
    for (int j = 1; j < n.D; ++j) {
      const auto [o, in] = v.matrix(pw(j));
      if (in == W + ic)
        n.skips.push_back(j - 1);
      else if (in != W)
        v.fail(pw(j), "input width " + std::to_string(in) + " is neither W (" + std::to_string(W) + ") nor W + " +
                          std::to_string(ic) + " (after a skip)");
      (void)o;
    }
    const std::string vw = "nerf.views_linears.0.weight";
    const auto [vo, vin] = v.matrix(vw);
    (void)vo;
    n.multires_view = multires_of(vin - W, 3);
    if (n.multires_view < 0)
      v.fail(vw, "input width " + std::to_string(vin) + " is not W (" + std::to_string(W) + ") + 3 (1 + 2 multires_view)");
  }
}

// The architecture from the tensor shapes (the checkpoint holds no config). See model.hpp.
ModelConfig infer_checkpoint_config(const CkptView& v, const LoadOptions& opt) {
  ModelConfig cfg;
  cfg.color_order = "bgr";
  infer_sdf_config(v, cfg.sdf);
  cfg.sdf.scale = opt.scale.value_or(1.f);
  infer_color_config(v, cfg.sdf.d_feature(), cfg.color);
  infer_nerf_config(v, cfg.nerf);
  if (opt.scale_mat) cfg.scale_mat = *opt.scale_mat;
  try {
    cfg.check();
  } catch (const Error& e) {
    throw Error(v.file, e.where, "architecture read from the shapes is not supported: " + e.detail);
  }
  return cfg;
}

NeusModel import_checkpoint(const TorchCheckpoint& tc, const std::string& file, const LoadOptions& opt) {
  const CkptView v{tc, file};
  for (const char* dict : {"sdf_network_fine", "color_network_fine", "variance_network_fine"})
    if (!v.has_prefix(std::string(dict) + "."))
      throw Error(file, dict, "not a NeuS checkpoint: no '" + std::string(dict) +
                                  "' state dict with tensors (top-level keys: " + top_keys_str(tc) + ")");
  const ModelConfig cfg = infer_checkpoint_config(v, opt);
  NeusModel m(cfg, NeusModel::NoInit{});
  // File names -> mneu names. Tensors under other top-level keys (e.g. 'optimizer') are ignored.
  const std::pair<const char*, const char*> map[] = {{"sdf_network_fine.", "sdf."},
                                                     {"color_network_fine.", "color."},
                                                     {"variance_network_fine.", ""},
                                                     {"nerf.", "nerf."}};
  std::map<std::string, Source> src;
  for (const auto& [key, t] : tc.tensors)
    for (const auto& [from, to] : map)
      if (key.compare(0, std::strlen(from), from) == 0) {
        src[to + key.substr(std::strlen(from))] =
            Source{key, "F32", t.shape, reinterpret_cast<const char*>(t.data.data())};
        break;
      }
  fill_params(m, src, file, [&](const std::string& n) {
    for (const auto& [from, to] : map)
      if (*to && n.compare(0, std::strlen(to), to) == 0) return from + n.substr(std::strlen(to));
    return "variance_network_fine." + n;
  });
  return m;
}

}  // namespace

std::vector<std::int64_t> file_shape(const std::string& name, const Tensorf& value) {
  if (name == NeusModel::kVariance) return {};
  const std::string bias = ".bias";
  if (name.size() >= bias.size() && name.compare(name.size() - bias.size(), bias.size(), bias) == 0)
    return {std::int64_t(value.size())};
  return {std::int64_t(value.rows()), std::int64_t(value.cols())};
}

void save_model(const NeusModel& model, const std::string& path) {
  SafeTensors st;
  st.metadata["format"] = kFormat;
  st.metadata["mneu_config"] = model_config_to_string(model.config());
  for (const auto& p : model.params().all())
    st.tensors[p.name()] = st_from_f32(p.value().data(), file_shape(p.name(), p.value()));
  write_safetensors(path, st);  // atomic: temporary name, then rename
}

NeusModel import_neus_checkpoint_bytes(std::string bytes, const std::string& name, const LoadOptions& opt) {
  const TorchCheckpoint tc = parse_torch_checkpoint(std::move(bytes), name);
  return import_checkpoint(tc, name, opt);
}

NeusModel import_neus_checkpoint(const std::string& path, const LoadOptions& opt) {
  return import_neus_checkpoint_bytes(read_file(path), path, opt);
}

NeusModel load_model(const std::string& path, const LoadOptions& opt) {
  std::string bytes = read_file(path);
  if (bytes.size() >= 2 && bytes[0] == 'P' && bytes[1] == 'K') return import_neus_checkpoint_bytes(std::move(bytes), path, opt);
  SafeTensors st;
  try {
    st = parse_safetensors(bytes, path);
  } catch (const Error& e) {
    throw Error(e.file, e.where,
                e.detail + " (a model is an mneu .safetensors file or an official NeuS .pth checkpoint)");
  }
  return load_mneu(st, path, opt);
}

}  // namespace mneu
