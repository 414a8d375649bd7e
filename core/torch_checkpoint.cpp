#include <mneu/core/torch_checkpoint.hpp>

#include <bit>
#include <cstring>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/pickle.hpp>
#include <mneu/core/zip.hpp>

namespace mneu {

static_assert(std::endian::native == std::endian::little, "torch storages are read as little-endian");

namespace {

using pickle::Kind;
using pickle::Value;

constexpr const char* kRebuildTensor = "torch._utils._rebuild_tensor_v2";

struct Reader {
  const ZipReader& zip;
  const std::string& name;
  std::string prefix;              // "<stem>/", or "" for an archive without a top folder
  std::uint64_t budget = 0;        // elements left to copy out (see read_tensor)

  [[noreturn]] void fail(const std::string& where, const std::string& what) const { throw Error(name, where, what); }

  std::int64_t integer(const Value& v, const std::string& where, const char* what) const {
    if (!v.is(Kind::Int)) fail(where, std::string(what) + " is " + v.describe() + ", expected an int");
    return v.i;
  }
  std::vector<std::int64_t> ints(const Value& v, const std::string& where, const char* what) const {
    if (!v.is(Kind::Tuple)) fail(where, std::string(what) + " is " + v.describe() + ", expected a tuple");
    std::vector<std::int64_t> out;
    for (const auto& x : v.items) {
      out.push_back(integer(*x, where, what));
      if (out.back() < 0) fail(where, std::string(what) + " has a negative entry");
    }
    return out;
  }

  // _rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata])
  TorchTensor read_tensor(const Value& obj, const std::string& where);
};

TorchTensor Reader::read_tensor(const Value& obj, const std::string& where) {
  if (obj.items.size() < 4 || !obj.items[0]->is(Kind::PersistentId))
    fail(where, "_rebuild_tensor_v2 called with unexpected arguments");
  const Value& pid = *obj.items[0]->items.at(0);
  if (!pid.is(Kind::Tuple) || pid.items.size() != 5 || !pid.items[0]->is(Kind::String) ||
      pid.items[0]->s != "storage" || !pid.items[1]->is(Kind::Global) || !pid.items[2]->is(Kind::String))
    fail(where, "persistent id is not ('storage', type, key, location, numel)");
  const std::string& type = pid.items[1]->s;
  const std::string entry = prefix + "data/" + pid.items[2]->s;
  const std::int64_t numel = integer(*pid.items[4], where, "storage numel");
  if (numel < 0) fail(where, "negative storage numel");
  std::size_t item = 0;
  if (type == "torch.FloatStorage") item = 4;
  else if (type == "torch.DoubleStorage") item = 8;
  else fail(where, "tensor of " + type + ": a float (FloatStorage or DoubleStorage) tensor is needed");

  const std::string_view bytes = zip.entry_data(entry);
  if (std::uint64_t(numel) > bytes.size() / item)
    fail("entry '" + entry + "'", "storage too short: " + std::to_string(bytes.size()) + " bytes for " +
                                      std::to_string(numel) + " elements of " + std::to_string(item) + " bytes");

  TorchTensor t;
  const std::int64_t offset = integer(*obj.items[1], where, "storage offset");
  t.shape = ints(*obj.items[2], where, "size");
  const std::vector<std::int64_t> stride = ints(*obj.items[3], where, "stride");
  if (stride.size() != t.shape.size()) fail(where, "size and stride have different lengths");
  if (offset < 0) fail(where, "negative storage offset");
  // The view must lie inside the storage: offset + sum (size_i - 1) * stride_i < numel.
  std::int64_t n = 1, last = offset;
  for (std::size_t k = 0; k < t.shape.size(); ++k) {
    std::int64_t reach = 0;
    if (__builtin_mul_overflow(n, t.shape[k], &n) ||
        (t.shape[k] > 0 && (__builtin_mul_overflow(t.shape[k] - 1, stride[k], &reach) ||
                            __builtin_add_overflow(last, reach, &last))))
      fail(where, "size or stride overflows");
  }
  if (n > 0 && last >= numel)
    fail(where, "view (offset " + std::to_string(offset) + ", last element " + std::to_string(last) +
                    ") runs past its storage of " + std::to_string(numel) + " elements");
  // A view may repeat elements (stride 0); a hostile file could thereby ask for far more memory than it
  // holds. The copies may not exceed one element per byte of the file, which real checkpoints never do.
  if (std::uint64_t(n) > budget) fail(where, "tensors hold more elements than the file could store");
  budget -= std::uint64_t(n);

  t.data.resize(std::size_t(n));
  std::vector<std::int64_t> idx(t.shape.size(), 0);
  std::int64_t at = offset;  // storage index of the current row-major element
  for (std::int64_t e = 0; e < n; ++e) {
    const char* p = bytes.data() + std::size_t(at) * item;
    if (item == 4) std::memcpy(&t.data[std::size_t(e)], p, 4);
    else {
      double d;
      std::memcpy(&d, p, 8);
      t.data[std::size_t(e)] = static_cast<float>(d);
    }
    for (std::size_t k = t.shape.size(); k-- > 0;) {  // odometer: last axis fastest
      if (++idx[k] < t.shape[k]) {
        at += stride[k];
        break;
      }
      at -= stride[k] * (t.shape[k] - 1);
      idx[k] = 0;
    }
  }
  return t;
}

}  // namespace

TorchCheckpoint parse_torch_checkpoint(std::string bytes, const std::string& name) {
  if (bytes.compare(0, 4, "\x80\x02\x8a\x0a") == 0)
    throw Error(name, "byte 0", "legacy torch.save format (PyTorch < 1.6) is not supported; re-save it with "
                                "torch.save(obj, path) from a newer PyTorch");
  const std::uint64_t file_size = bytes.size();
  const ZipReader zip(std::move(bytes), name);

  // The pickle is <folder>/data.pkl for a folder of any name.
  const ZipEntry* pkl = nullptr;
  for (const ZipEntry& e : zip.entries()) {
    const std::size_t slash = e.name.find('/');
    const bool top = e.name == "data.pkl" || (slash != std::string::npos && e.name.substr(slash) == "/data.pkl");
    if (!top) continue;
    if (pkl) throw Error(name, "entry '" + e.name + "'", "a second data.pkl (first: '" + pkl->name + "')");
    pkl = &e;
  }
  if (!pkl) throw Error(name, "", "no <folder>/data.pkl entry: not a torch.save checkpoint");
  Reader r{zip, name, pkl->name.substr(0, pkl->name.size() - 8), file_size};
  if (const ZipEntry* bo = zip.find(r.prefix + "byteorder"); bo && zip.read_entry(bo->name, false) != "little")
    throw Error(name, "entry '" + bo->name + "'", "storages are not little-endian");

  const std::string pkl_where = "entry '" + pkl->name + "'";
  const auto root = pickle::unpickle(zip.entry_data(pkl->name), name, pkl_where);
  if (!root->is(Kind::Dict)) throw Error(name, pkl_where, "top level is " + root->describe() + ", expected a dict");

  TorchCheckpoint ck;
  for (const auto& [k, v] : root->entries) {
    if (!k->is(Kind::String)) throw Error(name, pkl_where, "top-level key " + k->describe() + " is not a string");
    ck.top_keys.push_back(k->s);
    if (k->s == "iter_step") {
      if (!v->is(Kind::Int)) throw Error(name, pkl_where, "iter_step is " + v->describe() + ", expected an int");
      ck.iter_step = v->i;
    }
    if (!v->is(Kind::Dict)) continue;
    for (const auto& [pk, pv] : v->entries) {
      if (!pv->is(Kind::Object) || pv->s != kRebuildTensor) continue;
      if (!pk->is(Kind::String))
        throw Error(name, pkl_where, "tensor under " + k->s + " has key " + pk->describe() + ", not a string");
      const std::string key = k->s + "." + pk->s;
      ck.tensors[key] = r.read_tensor(*pv, "tensor '" + key + "'");
    }
  }
  return ck;
}

TorchCheckpoint read_torch_checkpoint(const std::string& path) { return parse_torch_checkpoint(read_file(path), path); }

}  // namespace mneu
