#include <mneu/core/npy.hpp>

#include <algorithm>
#include <bit>
#include <cstring>
#include <limits>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/core/zip.hpp>

namespace mneu {

static_assert(std::endian::native == std::endian::little, "mneu's binary readers assume a little-endian host");

namespace {

constexpr char kMagic[] = "\x93NUMPY";
constexpr std::size_t kMagicLen = 6;

// The element types mneu reads; anything else in a descr is refused.
constexpr const char* kDtypes[] = {"b1", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "f4", "f8"};

template <class T>
T load(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

// Calls f(value) for every element, converted to the arithmetic type it is stored as.
template <class F>
void for_each_value(const NpyArray& a, F&& f) {
  const char* p = a.data.data();
  const std::int64_t n = a.numel();
  const std::string& d = a.dtype;
  auto run = [&](auto tag) {
    using T = decltype(tag);
    for (std::int64_t i = 0; i < n; ++i) f(load<T>(p + std::size_t(i) * sizeof(T)));
  };
  if (d == "b1") run(std::uint8_t{});
  else if (d == "i1") run(std::int8_t{});
  else if (d == "i2") run(std::int16_t{});
  else if (d == "i4") run(std::int32_t{});
  else if (d == "i8") run(std::int64_t{});
  else if (d == "u1") run(std::uint8_t{});
  else if (d == "u2") run(std::uint16_t{});
  else if (d == "u4") run(std::uint32_t{});
  else if (d == "u8") run(std::uint64_t{});
  else if (d == "f4") run(float{});
  else if (d == "f8") run(double{});
  else throw Error("npy: unsupported dtype '" + d + "'");
}

// The header is a Python dict literal: {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }
struct HeaderParser {
  std::string_view s;
  const std::string& name;
  std::size_t i = 0;
  [[noreturn]] void fail(const std::string& what) const {
    throw Error(name, "header character " + std::to_string(i), what + " in header " + std::string(s));
  }
  void ws() {
    while (i < s.size() && (s[i] == ' ' || s[i] == '\t' || s[i] == '\n' || s[i] == '\r')) ++i;
  }
  bool eat(char c) {
    ws();
    if (i < s.size() && s[i] == c) return ++i, true;
    return false;
  }
  std::string str() {
    ws();
    if (i >= s.size() || (s[i] != '\'' && s[i] != '"')) fail("expected a quoted string");
    const char q = s[i++];
    const std::size_t b = i;
    while (i < s.size() && s[i] != q) {
      if (s[i] == '\\') fail("escapes are not supported");
      ++i;
    }
    if (i >= s.size()) fail("unterminated string");
    return std::string(s.substr(b, i++ - b));
  }
  bool boolean() {
    ws();
    if (s.substr(i, 4) == "True") return i += 4, true;
    if (s.substr(i, 5) == "False") return i += 5, false;
    fail("expected True or False");
  }
  std::int64_t integer() {
    ws();
    std::int64_t v = 0;
    const std::size_t b = i;
    while (i < s.size() && s[i] >= '0' && s[i] <= '9') {
      if (v > (std::numeric_limits<std::int64_t>::max() - 9) / 10) fail("shape dimension too large");
      v = v * 10 + (s[i++] - '0');
    }
    if (i == b) fail("expected a non-negative integer");
    if (i < s.size() && s[i] == 'L') ++i;  // written by Python 2
    return v;
  }
  std::vector<std::int64_t> tuple() {
    if (!eat('(')) fail("expected a shape tuple");
    std::vector<std::int64_t> v;
    while (!eat(')')) {
      if (v.size() >= 64) fail("more than 64 dimensions");
      v.push_back(integer());
      if (!eat(',')) {
        if (!eat(')')) fail("expected ',' or ')' in the shape");
        break;
      }
    }
    return v;
  }
};

struct Header {
  std::string descr;
  bool fortran = false;
  std::vector<std::int64_t> shape;
};

Header parse_header(std::string_view text, const std::string& name) {
  HeaderParser p{text, name};
  Header h;
  bool seen[3] = {false, false, false};
  if (!p.eat('{')) p.fail("expected '{'");
  while (!p.eat('}')) {
    const std::string key = p.str();
    if (!p.eat(':')) p.fail("expected ':'");
    if (key == "descr") {
      p.ws();
      if (p.i < text.size() && text[p.i] == '[')
        throw Error(name, "header", "structured dtypes are not supported");
      h.descr = p.str(), seen[0] = true;
    } else if (key == "fortran_order") {
      h.fortran = p.boolean(), seen[1] = true;
    } else if (key == "shape") {
      h.shape = p.tuple(), seen[2] = true;
    } else {
      p.fail("unexpected key '" + key + "'");
    }
    if (!p.eat(',')) {
      if (!p.eat('}')) p.fail("expected ',' or '}'");
      break;
    }
  }
  p.ws();
  if (p.i != text.size()) p.fail("unexpected text after the dict");
  if (!seen[0] || !seen[1] || !seen[2]) p.fail("missing one of 'descr', 'fortran_order', 'shape'");
  return h;
}

// Splits a descr such as '<f4' into the byte order and a supported dtype.
std::string parse_descr(const std::string& descr, const std::string& name, bool& big_endian) {
  const char order = descr.empty() ? '?' : descr[0];
  const std::string t = descr.size() > 1 ? descr.substr(1) : "";
  big_endian = order == '>';
  if (order == '<' || order == '>' || order == '|' || order == '=') {
    if (t == "?") return "b1";
    for (const char* d : kDtypes)
      if (t == d) return t;
  }
  std::string why = "unsupported dtype (expected bool, int, uint, float32 or float64)";
  if (t.empty() || (order != '<' && order != '>' && order != '|' && order != '='))
    why = "not a dtype (expected a byte order character and a type code)";
  else if (t[0] == 'O') why = "object arrays are not supported (they hold pickled Python objects)";
  else if (t[0] == 'V') why = "structured or void dtypes are not supported";
  else if (t[0] == 'U' || t[0] == 'S' || t[0] == 'a') why = "string arrays are not supported";
  else if (t[0] == 'c') why = "complex arrays are not supported";
  else if (t[0] == 'M' || t[0] == 'm') why = "datetime arrays are not supported";
  throw Error(name, "header", "dtype '" + descr + "': " + why);
}

std::int64_t product(const std::vector<std::int64_t>& shape, const std::string& name) {
  std::int64_t n = 1;
  for (std::int64_t d : shape)
    if (d < 0 || __builtin_mul_overflow(n, d, &n)) throw Error(name, "header", "shape product overflows");
  return n;
}

// Undoes Fortran order: element (i0, .., ik) sits at sum_j i_j * prod_{l<j} d_l in the file.
std::string fortran_to_c(std::string_view f, const std::vector<std::int64_t>& shape, std::size_t item) {
  const std::size_t nd = shape.size(), n = f.size() / item;
  std::string c(f.size(), '\0');
  std::vector<std::int64_t> idx(nd, 0), fstride(nd, 1);
  for (std::size_t j = 1; j < nd; ++j) fstride[j] = fstride[j - 1] * shape[j - 1];
  std::int64_t off = 0;  // Fortran offset of the current C-order multi-index
  for (std::size_t k = 0; k < n; ++k) {
    std::memcpy(c.data() + k * item, f.data() + std::size_t(off) * item, item);
    for (std::size_t j = nd; j-- > 0;) {  // odometer over the C order: last axis fastest
      if (++idx[j] < shape[j]) {
        off += fstride[j];
        break;
      }
      off -= fstride[j] * (shape[j] - 1);
      idx[j] = 0;
    }
  }
  return c;
}

template <class T>
NpyArray make(const T* data, const std::vector<std::int64_t>& shape, const char* dtype) {
  NpyArray a;
  a.dtype = dtype;
  a.shape = shape;
  const std::int64_t n = product(shape, "npy_array");
  a.data.assign(reinterpret_cast<const char*>(data), std::size_t(n) * sizeof(T));
  return a;
}

}  // namespace

std::int64_t NpyArray::numel() const { return product(shape, "NpyArray"); }

std::size_t NpyArray::itemsize() const { return dtype.size() >= 2 ? std::size_t(dtype[1] - '0') : 0; }

std::vector<double> NpyArray::values_f64() const {
  std::vector<double> v;
  v.reserve(std::size_t(numel()));
  for_each_value(*this, [&](auto x) { v.push_back(static_cast<double>(x)); });
  return v;
}

std::vector<float> NpyArray::values_f32() const {
  std::vector<float> v;
  v.reserve(std::size_t(numel()));
  for_each_value(*this, [&](auto x) { v.push_back(static_cast<float>(x)); });
  return v;
}

std::vector<std::int64_t> NpyArray::values_i64() const {
  if (is_float()) throw Error("npy: values_i64 of a float array (dtype " + dtype + ")");
  std::vector<std::int64_t> v;
  v.reserve(std::size_t(numel()));
  for_each_value(*this, [&](auto x) {
    if constexpr (std::is_same_v<decltype(x), std::uint64_t>)
      if (x > std::uint64_t(std::numeric_limits<std::int64_t>::max()))
        throw Error("npy: uint64 value " + std::to_string(x) + " does not fit int64");
    v.push_back(static_cast<std::int64_t>(x));
  });
  return v;
}

namespace {
template <class S>
Tensor<S> as_tensor(const NpyArray& a, const std::vector<S>& v) {
  if (a.shape.size() > 2) throw Error("npy: a " + std::to_string(a.shape.size()) + "-d array is not a 2-d tensor");
  const Eigen::Index r = a.shape.empty() ? 1 : a.shape[0], c = a.shape.size() == 2 ? a.shape[1] : 1;
  Tensor<S> t(r, c);
  std::copy(v.begin(), v.end(), t.data());
  return t;
}
}  // namespace

Tensor<float> NpyArray::tensor_f32() const { return as_tensor(*this, values_f32()); }
Tensor<double> NpyArray::tensor_f64() const { return as_tensor(*this, values_f64()); }

NpyArray npy_array(const float* d, const std::vector<std::int64_t>& s) { return make(d, s, "f4"); }
NpyArray npy_array(const double* d, const std::vector<std::int64_t>& s) { return make(d, s, "f8"); }
NpyArray npy_array(const std::int32_t* d, const std::vector<std::int64_t>& s) { return make(d, s, "i4"); }
NpyArray npy_array(const std::uint8_t* d, const std::vector<std::int64_t>& s) { return make(d, s, "u1"); }
NpyArray npy_array(const Tensor<float>& t) { return make(t.data(), {t.rows(), t.cols()}, "f4"); }
NpyArray npy_array(const Tensor<double>& t) { return make(t.data(), {t.rows(), t.cols()}, "f8"); }

NpyArray parse_npy(std::string_view b, const std::string& name) {
  if (b.size() < kMagicLen + 2 || b.substr(0, kMagicLen) != std::string_view(kMagic, kMagicLen))
    throw Error(name, "byte 0", "not a .npy file (bad magic)");
  const int major = static_cast<unsigned char>(b[6]), minor = static_cast<unsigned char>(b[7]);
  if (major < 1 || major > 3 || minor != 0)
    throw Error(name, "byte 6", "unsupported .npy version " + std::to_string(major) + "." + std::to_string(minor));
  const std::size_t len_bytes = major == 1 ? 2 : 4, start = kMagicLen + 2 + len_bytes;
  if (b.size() < start) throw Error(name, "byte 8", "truncated header length");
  std::uint64_t hlen = 0;
  for (std::size_t k = len_bytes; k-- > 0;) hlen = (hlen << 8) | static_cast<unsigned char>(b[8 + k]);
  if (hlen > b.size() - start)
    throw Error(name, "byte 8", "header of " + std::to_string(hlen) + " bytes runs past the end of the file");
  const Header h = parse_header(b.substr(start, hlen), name);
  NpyArray a;
  bool big = false;
  a.dtype = parse_descr(h.descr, name, big);
  a.shape = h.shape;
  a.fortran_order_on_disk = h.fortran;
  const std::int64_t n = product(a.shape, name);
  const std::size_t item = a.itemsize(), have = b.size() - start - hlen;
  if (std::uint64_t(n) > have / item)  // checked before any allocation
    throw Error(name, "byte " + std::to_string(start + hlen),
                "truncated: shape needs " + std::to_string(n) + " elements of " + std::to_string(item) +
                    " bytes, the file holds " + std::to_string(have) + " bytes");
  if (std::uint64_t(n) * item != have)
    throw Error(name, "byte " + std::to_string(start + hlen),
                std::to_string(have - std::uint64_t(n) * item) + " bytes after the array data");
  std::string_view raw = b.substr(start + hlen);
  a.data = h.fortran && a.shape.size() > 1 ? fortran_to_c(raw, a.shape, item) : std::string(raw);
  if (big && item > 1)
    for (std::size_t k = 0; k < a.data.size(); k += item) std::reverse(a.data.begin() + k, a.data.begin() + k + item);
  return a;
}

std::string serialize_npy(const NpyArray& a) {
  bool known = false;
  for (const char* d : kDtypes) known |= a.dtype == d;
  if (!known) throw Error("npy: cannot write dtype '" + a.dtype + "'");
  if (std::uint64_t(a.numel()) * a.itemsize() != a.data.size())
    throw Error("npy: data holds " + std::to_string(a.data.size()) + " bytes, shape needs " +
                std::to_string(std::uint64_t(a.numel()) * a.itemsize()));
  // The same bytes as numpy 1.24's np.save: sorted keys, room for the first axis to grow to 21
  // digits, spaces up to a 64-byte boundary, a final newline.
  std::string shape = "(";
  for (std::size_t k = 0; k < a.shape.size(); ++k) shape += (k ? ", " : "") + std::to_string(a.shape[k]);
  shape += a.shape.size() == 1 ? ",)" : ")";
  std::string h = std::string("{'descr': '") + (a.itemsize() == 1 ? '|' : '<') + a.dtype +
                  "', 'fortran_order': False, 'shape': " + shape + ", }";
  if (!a.shape.empty()) h.append(21 - std::min<std::size_t>(21, std::to_string(a.shape[0]).size()), ' ');
  const bool v2 = h.size() + 1 + 64 > 0xFFFF;
  const std::size_t prefix = kMagicLen + (v2 ? 6 : 4), hlen = h.size() + 1;
  const std::size_t pad = 64 - (prefix + hlen) % 64;
  h.append(pad, ' ');
  h += '\n';
  std::string out(kMagic, kMagicLen);
  out += char(v2 ? 2 : 1);
  out += char(0);
  for (std::size_t k = 0; k < (v2 ? 4u : 2u); ++k) out += char((h.size() >> (8 * k)) & 0xFF);
  out += h;
  out += a.data;
  return out;
}

NpyArray read_npy(const std::string& path) { return parse_npy(read_file(path), path); }

void write_npy(const std::string& path, const NpyArray& a) { write_file_atomic(path, serialize_npy(a)); }
void write_npy(const std::string& p, const float* d, const std::vector<std::int64_t>& s) { write_npy(p, npy_array(d, s)); }
void write_npy(const std::string& p, const double* d, const std::vector<std::int64_t>& s) { write_npy(p, npy_array(d, s)); }
void write_npy(const std::string& p, const std::int32_t* d, const std::vector<std::int64_t>& s) { write_npy(p, npy_array(d, s)); }
void write_npy(const std::string& p, const std::uint8_t* d, const std::vector<std::int64_t>& s) { write_npy(p, npy_array(d, s)); }
void write_npy(const std::string& p, const Tensor<float>& t) { write_npy(p, npy_array(t)); }
void write_npy(const std::string& p, const Tensor<double>& t) { write_npy(p, npy_array(t)); }

std::map<std::string, NpyArray> read_npz(const std::string& path) {
  const ZipReader zip = ZipReader::open(path);
  std::map<std::string, NpyArray> out;
  for (const ZipEntry& e : zip.entries()) {
    std::string key = e.name;
    if (key.size() > 4 && key.compare(key.size() - 4, 4, ".npy") == 0) key.resize(key.size() - 4);
    out[key] = parse_npy(zip.read_entry(e.name, true), path + ": entry '" + e.name + "'");
  }
  return out;
}

void write_npz(const std::string& path, const std::map<std::string, NpyArray>& arrays) {
  ZipWriter zip;
  for (const auto& [key, a] : arrays) zip.add(key + ".npy", serialize_npy(a));
  write_file_atomic(path, zip.finish());
}

}  // namespace mneu
