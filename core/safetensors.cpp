#include <mneu/core/safetensors.hpp>

#include <algorithm>
#include <bit>
#include <cstring>
#include <set>

#include <nlohmann/json.hpp>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

static_assert(std::endian::native == std::endian::little,
              "safetensors data is little-endian; tensor bytes are copied as they are");

namespace {

using json = nlohmann::json;

// The reference implementation refuses headers above 100 MB; so do we, before allocating.
constexpr std::uint64_t kMaxHeader = 100u << 20;
// Deepest nesting a valid header has: root {} > entry {} > shape [] ; one spare level.
constexpr int kMaxDepth = 4;
constexpr const char* kMetaKey = "__metadata__";

std::string where_tensor(const std::string& name) { return "tensor '" + name + "'"; }

// Element count of a shape times the element size, or an Error on negative dims or overflow.
std::uint64_t byte_count(const std::vector<std::int64_t>& shape, std::size_t elem,
                         const std::string& file, const std::string& where) {
  std::uint64_t n = elem;
  for (std::int64_t d : shape) {
    if (d < 0) throw Error(file, where, "shape has negative dimension " + std::to_string(d));
    if (__builtin_mul_overflow(n, static_cast<std::uint64_t>(d), &n))
      throw Error(file, where, "shape product times dtype size overflows 64 bits");
  }
  return n;
}

std::string quoted(const std::string& s, const std::string& file) {
  try {
    return json(s).dump();
  } catch (const json::exception& e) {
    throw Error(file, "name '" + s + "'", std::string("not valid UTF-8: ") + e.what());
  }
}

// A JSON value that is a non-negative integer (nlohmann parses 2 as unsigned, -2 as integer and
// 2.0 or 1e30 as float: only the first is accepted).
bool as_u64(const json& v, std::uint64_t& out) {
  if (!v.is_number_unsigned()) return false;
  out = v.get<std::uint64_t>();
  return true;
}

struct Entry {
  std::string name;
  std::uint64_t begin, end;
};

// Parses the header text, rejecting duplicate keys at any level (nlohmann would keep the last one
// silently) and nesting deeper than any valid header (no unbounded work on hostile input).
json parse_json_header(std::string_view text, const std::string& file) {
  std::vector<std::set<std::string>> keys;  // one set per open object
  auto cb = [&](int depth, json::parse_event_t ev, json& parsed) -> bool {
    switch (ev) {
      case json::parse_event_t::object_start:
      case json::parse_event_t::array_start:
        if (depth >= kMaxDepth)
          throw Error(file, "header", "JSON nested deeper than a safetensors header can be");
        if (ev == json::parse_event_t::object_start) keys.emplace_back();
        break;
      case json::parse_event_t::object_end:
        if (!keys.empty()) keys.pop_back();
        break;
      case json::parse_event_t::key:
        if (!keys.empty() && !keys.back().insert(parsed.get<std::string>()).second)
          throw Error(file, "header", "duplicate key " + parsed.dump());
        break;
      default:
        break;
    }
    return true;
  };
  try {
    return json::parse(text.begin(), text.end(), cb);
  } catch (const json::exception& e) {
    throw Error(file, "header", std::string("not valid JSON: ") + e.what());
  }
}

}  // namespace

std::size_t st_dtype_size(std::string_view d) {
  if (d == "F64" || d == "I64" || d == "U64") return 8;
  if (d == "F32" || d == "I32" || d == "U32") return 4;
  if (d == "F16" || d == "BF16" || d == "I16" || d == "U16") return 2;
  if (d == "I8" || d == "U8" || d == "BOOL" || d == "F8_E4M3" || d == "F8_E5M2") return 1;
  return 0;
}

std::int64_t StTensor::numel() const {
  std::int64_t n = 1;
  for (std::int64_t d : shape) n *= d;
  return n;
}

namespace {

// IEEE half to float, by bits (subnormals, infinities and NaN included).
float half_to_float(std::uint16_t h) {
  std::uint32_t sign = std::uint32_t(h & 0x8000u) << 16, exp = (h >> 10) & 0x1fu, man = h & 0x3ffu;
  std::uint32_t bits;
  if (exp == 0x1f) {
    bits = sign | 0x7f800000u | (man << 13);
  } else if (exp != 0) {
    bits = sign | ((exp + 112) << 23) | (man << 13);
  } else if (man == 0) {
    bits = sign;
  } else {  // subnormal half: normalise
    int e = -1;
    do { ++e; man <<= 1; } while ((man & 0x400u) == 0);
    bits = sign | std::uint32_t(112 - e) << 23 | ((man & 0x3ffu) << 13);
  }
  return std::bit_cast<float>(bits);
}

template <class Out>
std::vector<Out> convert(const StTensor& t, const char* fn) {
  std::size_t n = t.bytes.size() / std::max<std::size_t>(1, st_dtype_size(t.dtype));
  std::vector<Out> out(n);
  const char* p = t.bytes.data();
  auto each = [&](auto tag, auto f) {
    using T = decltype(tag);
    for (std::size_t i = 0; i < n; ++i) {
      T v;
      std::memcpy(&v, p + i * sizeof(T), sizeof(T));
      out[i] = static_cast<Out>(f(v));
    }
  };
  if (t.dtype == "F32") each(float{}, [](float v) { return v; });
  else if (t.dtype == "F64") each(double{}, [](double v) { return v; });
  else if (t.dtype == "F16") each(std::uint16_t{}, [](std::uint16_t v) { return half_to_float(v); });
  else if (t.dtype == "BF16")
    each(std::uint16_t{}, [](std::uint16_t v) { return std::bit_cast<float>(std::uint32_t(v) << 16); });
  else throw Error("", fn, "tensor has dtype " + t.dtype + "; expected F32, F64, F16 or BF16");
  return out;
}

}  // namespace

std::vector<float> StTensor::as_f32() const { return convert<float>(*this, "as_f32"); }
std::vector<double> StTensor::as_f64() const { return convert<double>(*this, "as_f64"); }

namespace {

// The 8-byte little-endian header length, then the JSON header object; n: its length.
json read_header(std::string_view bytes, const std::string& file, std::uint64_t& n) {
  if (bytes.size() < 8)
    throw Error(file, "byte 0", "file is " + std::to_string(bytes.size()) +
                                    " bytes; expected at least the 8-byte header length");
  n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | static_cast<unsigned char>(bytes[i]);
  if (n > kMaxHeader)
    throw Error(file, "byte 0", "header length " + std::to_string(n) + " exceeds the 100 MB limit");
  if (n > bytes.size() - 8)
    throw Error(file, "byte 0", "header length " + std::to_string(n) + " exceeds the " +
                                    std::to_string(bytes.size() - 8) + " bytes after it");
  std::string_view text = bytes.substr(8, n);
  if (text.empty() || text.front() != '{')
    throw Error(file, "header", "expected a JSON object starting with '{'");
  json h = parse_json_header(text, file);
  if (!h.is_object()) throw Error(file, "header", "expected a JSON object");
  return h;
}

void read_metadata(const json& v, const std::string& file, SafeTensors& st) {
  if (!v.is_object()) throw Error(file, kMetaKey, "expected an object of string values");
  for (auto& [k, s] : v.items()) {
    if (!s.is_string())
      throw Error(file, std::string(kMetaKey) + "." + k, "expected a string, found " + s.dump());
    st.metadata[k] = s.get<std::string>();
  }
}

std::vector<std::int64_t> read_shape(const json& js, const std::string& file, const std::string& w) {
  if (!js.is_array()) throw Error(file, w, "shape: expected an array of integers");
  std::vector<std::int64_t> shape;
  for (const json& d : js) {
    if (d.is_number_integer() && d.get<std::int64_t>() < 0)
      throw Error(file, w, "shape has negative dimension " + d.dump());
    std::uint64_t u;
    if (!as_u64(d, u) || u > std::uint64_t(INT64_MAX))
      throw Error(file, w, "shape: expected non-negative integers, found " + d.dump());
    shape.push_back(static_cast<std::int64_t>(u));
  }
  return shape;
}

// One tensor's header entry: dtype, shape and data_offsets, checked against the data buffer.
StTensor read_tensor(const std::string& name, const json& v, std::string_view buffer, const std::string& file,
                     Entry& entry) {
  std::string w = where_tensor(name);
  if (!v.is_object()) throw Error(file, w, "expected an object with dtype, shape, data_offsets");
  for (const char* f : {"dtype", "shape", "data_offsets"})
    if (!v.contains(f)) throw Error(file, w, std::string("missing field '") + f + "'");
  const json &jd = v["dtype"], &js = v["shape"], &jo = v["data_offsets"];
  if (!jd.is_string()) throw Error(file, w, "dtype: expected a string");
  StTensor t;
  t.dtype = jd.get<std::string>();
  std::size_t elem = st_dtype_size(t.dtype);
  if (elem == 0) throw Error(file, w, "unknown dtype '" + t.dtype + "'");
  t.shape = read_shape(js, file, w);
  std::uint64_t size = byte_count(t.shape, elem, file, w);
  std::uint64_t b, e;
  if (!jo.is_array() || jo.size() != 2 || !as_u64(jo[0], b) || !as_u64(jo[1], e))
    throw Error(file, w, "data_offsets: expected [begin, end] non-negative integers");
  if (e < b) throw Error(file, w, "data_offsets end " + std::to_string(e) + " < begin " + std::to_string(b));
  if (e - b != size)
    throw Error(file, w, "data_offsets span " + std::to_string(e - b) + " bytes; dtype " + t.dtype +
                             " and shape need " + std::to_string(size));
  if (e > buffer.size())
    throw Error(file, w, "data_offsets end " + std::to_string(e) + " beyond the " +
                             std::to_string(buffer.size()) + "-byte data buffer");
  t.bytes.assign(buffer.substr(b, e - b));
  entry = {name, b, e};
  return t;
}

// The spec requires the buffer to be covered exactly: no overlaps, no holes, nothing after.
void check_coverage(std::vector<Entry>& entries, std::size_t buffer_size, const std::string& file) {
  std::sort(entries.begin(), entries.end(), [](const Entry& x, const Entry& y) {
    return x.begin != y.begin ? x.begin < y.begin : x.end < y.end;
  });
  std::uint64_t pos = 0;
  std::string prev;
  for (const Entry& en : entries) {
    if (en.begin < pos)
      throw Error(file, where_tensor(en.name), "data_offsets [" + std::to_string(en.begin) + ", " +
                                                   std::to_string(en.end) + "] overlap tensor '" + prev + "'");
    if (en.begin > pos)
      throw Error(file, where_tensor(en.name), "hole in the data buffer: bytes " + std::to_string(pos) +
                                                   ".." + std::to_string(en.begin) + " belong to no tensor");
    pos = en.end;
    prev = en.name;
  }
  if (pos != buffer_size)
    throw Error(file, "data buffer", std::to_string(buffer_size - pos) +
                                         " bytes after the last tensor belong to no tensor");
}

}  // namespace

SafeTensors parse_safetensors(std::string_view bytes, const std::string& file) {
  std::uint64_t n = 0;
  const json h = read_header(bytes, file, n);
  std::string_view buffer = bytes.substr(8 + n);
  SafeTensors st;
  std::vector<Entry> entries;
  for (auto& [name, v] : h.items()) {
    if (name == kMetaKey) {
      read_metadata(v, file, st);
      continue;
    }
    Entry entry;
    StTensor t = read_tensor(name, v, buffer, file, entry);
    entries.push_back(entry);
    st.tensors.emplace(name, std::move(t));
  }
  check_coverage(entries, buffer.size(), file);
  return st;
}

SafeTensors read_safetensors(const std::string& path) { return parse_safetensors(read_file(path), path); }

std::string serialize_safetensors(const SafeTensors& st) {
  const std::string file = "<safetensors being written>";
  std::string head = "{";
  if (!st.metadata.empty()) {
    head += quoted(kMetaKey, file) + ":{";
    bool first = true;
    for (auto& [k, v] : st.metadata) {
      if (!first) head += ',';
      head += quoted(k, file) + ":" + quoted(v, file);
      first = false;
    }
    head += "}";
  }
  std::uint64_t off = 0;
  for (auto& [name, t] : st.tensors) {
    std::string w = where_tensor(name);
    if (name == kMetaKey) throw Error(file, w, "a tensor may not be named __metadata__");
    std::size_t elem = st_dtype_size(t.dtype);
    if (elem == 0) throw Error(file, w, "unknown dtype '" + t.dtype + "'");
    std::uint64_t size = byte_count(t.shape, elem, file, w);
    if (size != t.bytes.size())
      throw Error(file, w, "holds " + std::to_string(t.bytes.size()) + " bytes; dtype and shape need " +
                               std::to_string(size));
    if (head.size() > 1) head += ",";
    head += quoted(name, file) + ":{\"dtype\":" + quoted(t.dtype, file) + ",\"shape\":[";
    for (std::size_t i = 0; i < t.shape.size(); ++i) {
      if (i) head += ',';
      head += std::to_string(t.shape[i]);
    }
    head += "],\"data_offsets\":[" + std::to_string(off) + "," + std::to_string(off + size) + "]}";
    off += size;
  }
  head += "}";
  // Pad with spaces, as the reference writer does, so the data buffer starts 8-byte aligned.
  head.append((8 - head.size() % 8) % 8, ' ');

  std::string out;
  out.reserve(8 + head.size() + off);
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((std::uint64_t(head.size()) >> (8 * i)) & 0xff));
  out += head;
  for (auto& [name, t] : st.tensors) out += t.bytes;
  return out;
}

void write_safetensors(const std::string& path, const SafeTensors& st) {
  std::string bytes;
  try {
    bytes = serialize_safetensors(st);
  } catch (const Error& e) {
    throw Error(path, e.where, e.detail);
  }
  write_file_atomic(path, bytes);
}

StTensor st_from_f32(const float* data, std::vector<std::int64_t> shape) {
  StTensor t{"F32", std::move(shape), {}};
  std::size_t n = static_cast<std::size_t>(byte_count(t.shape, sizeof(float), "", "st_from_f32"));
  t.bytes.assign(reinterpret_cast<const char*>(data), n);
  return t;
}

StTensor st_from_f64(const double* data, std::vector<std::int64_t> shape) {
  StTensor t{"F64", std::move(shape), {}};
  std::size_t n = static_cast<std::size_t>(byte_count(t.shape, sizeof(double), "", "st_from_f64"));
  t.bytes.assign(reinterpret_cast<const char*>(data), n);
  return t;
}

}  // namespace mneu
