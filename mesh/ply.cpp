#include <mneu/mesh/ply.hpp>

#include <algorithm>
#include <array>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <optional>
#include <type_traits>
#include <unordered_set>
#include <vector>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

namespace {

// ---------------------------------------------------------------------------------------------------
// Types and header

enum class Type : std::uint8_t { I8, U8, I16, U16, I32, U32, F32, F64 };
constexpr std::size_t kSize[] = {1, 1, 2, 2, 4, 4, 4, 8};
constexpr const char* kTypeName[] = {"char", "uchar", "short", "ushort", "int", "uint", "float", "double"};
constexpr double kTypeMin[] = {-128, 0, -32768, 0, -2147483648.0, 0};
constexpr double kTypeMax[] = {127, 255, 32767, 65535, 2147483647.0, 4294967295.0};

std::size_t size_of(Type t) { return kSize[static_cast<int>(t)]; }
const char* name_of(Type t) { return kTypeName[static_cast<int>(t)]; }
bool is_int(Type t) { return t < Type::F32; }

// A polygon with more corners than this is taken for corruption rather than geometry.
constexpr std::uint64_t kMaxPolygonCorners = 1000;

std::optional<Type> parse_type(std::string_view s) {
  static constexpr std::pair<std::string_view, Type> names[] = {
      {"char", Type::I8},    {"int8", Type::I8},     {"uchar", Type::U8},    {"uint8", Type::U8},
      {"short", Type::I16},  {"int16", Type::I16},   {"ushort", Type::U16},  {"uint16", Type::U16},
      {"int", Type::I32},    {"int32", Type::I32},   {"uint", Type::U32},    {"uint32", Type::U32},
      {"float", Type::F32},  {"float32", Type::F32}, {"double", Type::F64},  {"float64", Type::F64}};
  for (const auto& [n, t] : names)
    if (n == s) return t;
  return std::nullopt;
}

struct Prop {
  std::string name;
  Type type = Type::F32;  // the value type, or the item type of a list
  bool list = false;
  Type count_type = Type::U8;
  std::size_t line = 0;
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Prop> props;
  std::size_t line = 0;
};

enum class Format { Ascii, BinaryLE, BinaryBE };

struct Header {
  Format format = Format::Ascii;
  std::vector<Element> elements;
  std::vector<std::string> comments;
  std::size_t body = 0;       // byte offset just past the end_header line
  std::size_t body_line = 1;  // line number at that offset
};

bool is_blank(char c) { return c == ' ' || c == '\t'; }

std::vector<std::string_view> split(std::string_view s) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && is_blank(s[i])) ++i;
    const std::size_t b = i;
    while (i < s.size() && !is_blank(s[i])) ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
  return out;
}

// The text of a comment/obj_info line after its keyword and one separating blank, kept verbatim.
std::string rest_of(std::string_view line, std::size_t keyword_len) {
  std::size_t i = line.find_first_not_of(" \t");
  i += keyword_len;
  if (i < line.size()) ++i;
  return std::string(line.substr(std::min(i, line.size())));
}

// The first line must be "ply" (trailing blanks and CR tolerated).
void check_magic(std::string_view b, const std::string& name) {
  if (b.empty()) throw Error(name, "byte 0", "empty file, expected a PLY header starting with 'ply'");
  std::string_view first = b.substr(0, std::min(b.find('\n'), std::size_t(64)));
  while (!first.empty() && (first.back() == '\r' || is_blank(first.back()))) first.remove_suffix(1);
  if (first != "ply" || b.find('\n') == std::string_view::npos)
    throw Error(name, "byte 0", "not a PLY file: the first line must be 'ply', found " + quote_token(b.substr(0, 8)));
}

using Tokens = std::vector<std::string_view>;

Format parse_format(const Tokens& tok, const std::string& name, const std::string& where) {
  if (tok.size() != 3) throw Error(name, where, "expected 'format <ascii|binary_little_endian|binary_big_endian> 1.0'");
  Format f;
  if (tok[1] == "ascii") f = Format::Ascii;
  else if (tok[1] == "binary_little_endian") f = Format::BinaryLE;
  else if (tok[1] == "binary_big_endian") f = Format::BinaryBE;
  else throw Error(name, where, "unknown format " + quote_token(tok[1]) + ", expected ascii, binary_little_endian or binary_big_endian");
  if (tok[2] != "1.0" && tok[2] != "1") throw Error(name, where, "unsupported PLY version " + quote_token(tok[2]) + ", expected 1.0");
  return f;
}

Element parse_element(const Tokens& tok, const Header& h, std::size_t line, const std::string& name,
                      const std::string& where) {
  Element e;
  const auto r = tok.size() == 3 ? std::from_chars(tok[2].data(), tok[2].data() + tok[2].size(), e.count)
                                 : std::from_chars_result{nullptr, std::errc::invalid_argument};
  if (r.ec != std::errc() || r.ptr != tok[2].data() + tok[2].size())
    throw Error(name, where, "expected 'element <name> <count>' with a non-negative integer count");
  e.name = std::string(tok[1]);
  e.line = line;
  for (const auto& other : h.elements)
    if (other.name == e.name && (e.name == "vertex" || e.name == "face"))
      throw Error(name, where, "a second '" + e.name + "' element");
  return e;
}

Prop parse_property(const Tokens& tok, std::size_t line, const std::string& name, const std::string& where) {
  Prop p;
  p.line = line;
  if (tok.size() >= 2 && tok[1] == "list") {
    if (tok.size() != 5) throw Error(name, where, "expected 'property list <count type> <item type> <name>'");
    const auto ct = parse_type(tok[2]), it = parse_type(tok[3]);
    if (!ct || !is_int(*ct)) throw Error(name, where, "list count type " + quote_token(tok[2]) + " is not an integer type");
    if (!it) throw Error(name, where, "unknown list item type " + quote_token(tok[3]));
    p.list = true;
    p.count_type = *ct;
    p.type = *it;
    p.name = std::string(tok[4]);
  } else {
    if (tok.size() != 3) throw Error(name, where, "expected 'property <type> <name>'");
    const auto t = parse_type(tok[1]);
    if (!t) throw Error(name, where, "unknown property type " + quote_token(tok[1]));
    p.type = *t;
    p.name = std::string(tok[2]);
  }
  return p;
}

Header parse_header(std::string_view b, const std::string& name) {
  check_magic(b, name);
  Header h;
  bool have_format = false;
  std::unordered_set<std::string> prop_names;  // of the current element: a set, so a hostile header of
                                               // a million properties is not quadratic
  std::size_t pos = 0, line = 0;
  for (;;) {
    if (pos >= b.size())
      throw Error(name, "line " + std::to_string(line), "missing end_header: the file ends inside the header");
    const std::size_t nl = b.find('\n', pos);
    const std::size_t end = nl == std::string_view::npos ? b.size() : nl;
    std::string_view text = b.substr(pos, end - pos);
    if (!text.empty() && text.back() == '\r') text.remove_suffix(1);
    pos = nl == std::string_view::npos ? b.size() : nl + 1;
    ++line;
    const std::string where = "line " + std::to_string(line);
    if (line == 1) continue;  // "ply", checked above

    const Tokens tok = split(text);
    if (tok.empty()) continue;  // tolerated: some writers leave blank lines
    const std::string_view key = tok[0];
    if (key == "end_header") {
      if (!have_format) throw Error(name, where, "end_header before any 'format' line");
      h.body = pos;
      h.body_line = line + 1;
      return h;
    } else if (key == "comment" || key == "obj_info") {
      h.comments.push_back(rest_of(text, key.size()));
    } else if (key == "format") {
      if (have_format) throw Error(name, where, "a second 'format' line");
      h.format = parse_format(tok, name, where);
      have_format = true;
    } else if (key == "element") {
      h.elements.push_back(parse_element(tok, h, line, name, where));
      prop_names.clear();
    } else if (key == "property") {
      if (h.elements.empty()) throw Error(name, where, "'property' before any 'element'");
      Prop p = parse_property(tok, line, name, where);
      Element& e = h.elements.back();
      if (!prop_names.insert(p.name).second)
        throw Error(name, where, "property '" + p.name + "' repeated in element '" + e.name + "'");
      e.props.push_back(std::move(p));
    } else {
      throw Error(name, where, "unknown header keyword " + quote_token(key));
    }
  }
}

// ---------------------------------------------------------------------------------------------------
// What each property of the vertex and face elements becomes

enum class Role { Skip, X, Y, Z, R, G, B, A, Scalar, Indices };

struct Plan {
  int vertex = -1, face = -1;               // element indices, -1 when absent
  std::vector<Role> vroles, froles;         // one per property
  std::vector<float> vdiv;                  // colour divisor per vertex property (255 for uchar...)
  std::vector<int> vscalar;                 // index into Mesh::scalars per vertex property, or -1
  std::vector<std::string> scalar_names;
  bool colors = false;
};

Plan make_plan(const Header& h, const std::string& name) {
  Plan plan;
  for (std::size_t i = 0; i < h.elements.size(); ++i) {
    if (h.elements[i].name == "vertex") plan.vertex = int(i);
    if (h.elements[i].name == "face") plan.face = int(i);
  }
  if (plan.vertex < 0) throw Error(name, "line " + std::to_string(h.body_line - 1), "no 'element vertex' in the header");

  const Element& ve = h.elements[plan.vertex];
  if (ve.count > std::uint64_t(std::numeric_limits<std::int32_t>::max()))
    throw Error(name, "line " + std::to_string(ve.line), "vertex count " + std::to_string(ve.count) + " exceeds 2^31-1");
  std::array<int, 8> seen{};  // how often each role X..A was assigned
  for (const Prop& p : ve.props) {
    const std::string where = "line " + std::to_string(p.line);
    Role r = Role::Skip;
    float div = 1.0f;
    const std::string& n = p.name;
    if (n == "x") r = Role::X;
    else if (n == "y") r = Role::Y;
    else if (n == "z") r = Role::Z;
    else if (n == "red" || n == "r") r = Role::R;
    else if (n == "green" || n == "g") r = Role::G;
    else if (n == "blue" || n == "b") r = Role::B;
    else if (n == "alpha" || n == "a") r = Role::A;
    else if (n == "nx" || n == "ny" || n == "nz") r = Role::Skip;
    else if (!p.list && (p.type == Type::F32 || p.type == Type::F64)) r = Role::Scalar;

    if (r >= Role::X && r <= Role::A) {
      if (p.list) throw Error(name, where, "vertex property '" + n + "' is a list, expected a scalar");
      if (++seen[int(r)] > 1) throw Error(name, where, "vertex property '" + n + "' given twice (under two names)");
    }
    if (r >= Role::R && r <= Role::A) {
      if (p.type == Type::U8) div = 255.0f;
      else if (p.type == Type::U16) div = 65535.0f;
      else if (p.type != Type::F32 && p.type != Type::F64)
        throw Error(name, where, "colour property '" + n + "' has type " + name_of(p.type) +
                                     ", expected uchar, ushort, float or double");
    }
    plan.vroles.push_back(r);
    plan.vdiv.push_back(div);
    plan.vscalar.push_back(r == Role::Scalar ? int(plan.scalar_names.size()) : -1);
    if (r == Role::Scalar) plan.scalar_names.push_back(n);
  }
  const std::string vwhere = "line " + std::to_string(ve.line);
  for (Role r : {Role::X, Role::Y, Role::Z})
    if (!seen[int(r)]) throw Error(name, vwhere, std::string("vertex element has no property '") + "xyz"[int(r) - 1] + "'");
  const int ncol = seen[int(Role::R)] + seen[int(Role::G)] + seen[int(Role::B)];
  if ((ncol != 0 && ncol != 3) || (ncol == 0 && seen[int(Role::A)]))
    throw Error(name, vwhere, "incomplete vertex colour: expected all of red green blue (alpha optional)");
  plan.colors = ncol == 3;

  if (plan.face >= 0) {
    const Element& fe = h.elements[plan.face];
    for (const Prop& p : fe.props) {
      Role r = Role::Skip;
      if (p.name == "vertex_indices" || p.name == "vertex_index") {
        const std::string where = "line " + std::to_string(p.line);
        if (!p.list) throw Error(name, where, "face property '" + p.name + "' is not a list");
        if (!is_int(p.type)) throw Error(name, where, "face indices have type " + std::string(name_of(p.type)) + ", expected an integer type");
        if (std::count(plan.froles.begin(), plan.froles.end(), Role::Indices))
          throw Error(name, where, "both 'vertex_indices' and 'vertex_index' on faces");
        r = Role::Indices;
      }
      plan.froles.push_back(r);
    }
    if (!std::count(plan.froles.begin(), plan.froles.end(), Role::Indices))
      throw Error(name, "line " + std::to_string(fe.line), "face element has no 'vertex_indices' list");
  }
  return plan;
}

// Rejects a header whose counts the body cannot hold, before anything is allocated: each element
// instance needs at least its scalars, its list counts and (faces) 3 indices; in ascii every value
// is a token of at least one character plus a separator.
void check_counts_fit(const Header& h, const Plan& plan, std::size_t file_size, const std::string& name) {
  const bool ascii = h.format == Format::Ascii;
  const std::uint64_t remaining = file_size - h.body;
  const std::uint64_t budget = ascii ? (remaining + 1) / 2 : remaining;  // tokens or bytes
  std::uint64_t need = 0;
  for (std::size_t ei = 0; ei < h.elements.size(); ++ei) {
    const Element& e = h.elements[ei];
    std::uint64_t unit = 0;
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      const Prop& p = e.props[k];
      const bool indices = int(ei) == plan.face && plan.froles[k] == Role::Indices;
      if (ascii) unit += 1 + (indices ? 3 : 0);
      else unit += p.list ? size_of(p.count_type) + (indices ? 3 * size_of(p.type) : 0) : size_of(p.type);
    }
    if (unit == 0 || e.count == 0) continue;
    if (e.count > (budget - need) / unit)
      throw Error(name, "line " + std::to_string(e.line),
                  "element '" + e.name + "' promises " + std::to_string(e.count) + " entries of at least " +
                      std::to_string(unit) + (ascii ? " values" : " bytes") + " each, but only " +
                      std::to_string(remaining) + " bytes follow the header");
    need += e.count * unit;
  }
}

// ---------------------------------------------------------------------------------------------------
// Body readers: the same element loop runs over binary bytes or ascii tokens.

// What is being read, for messages; formatted only when an error is thrown.
struct Ctx {
  const Element* e;
  std::uint64_t i;
  const Prop* p;
};
std::string describe(const Ctx& c) {
  return "property '" + c.p->name + "' of " + c.e->name + " " + std::to_string(c.i);
}

class BinaryIn {
 public:
  BinaryIn(std::string_view b, std::size_t pos, bool big_endian, const std::string& name)
      : b_(b), pos_(pos), swap_(big_endian != (std::endian::native == std::endian::big)), name_(name) {}

  // Reads one value of type t; every value fits a double exactly except double itself.
  double value(Type t, const Ctx& c) {
    const std::size_t n = size_of(t);
    need(n, c, name_of(t));
    last_ = pos_;
    const unsigned char* u = reinterpret_cast<const unsigned char*>(b_.data()) + pos_;
    pos_ += n;
    switch (t) {
      case Type::I8: return load<std::int8_t>(u);
      case Type::U8: return load<std::uint8_t>(u);
      case Type::I16: return load<std::int16_t>(u);
      case Type::U16: return load<std::uint16_t>(u);
      case Type::I32: return load<std::int32_t>(u);
      case Type::U32: return load<std::uint32_t>(u);
      case Type::F32: return load<float>(u);
      case Type::F64: return load<double>(u);
    }
    return 0;
  }
  void skip_items(std::uint64_t count, Type t, const Ctx& c) {
    const std::uint64_t n = count * size_of(t);  // count < 2^32 (integer count types), no overflow
    need(n, c, "list items");
    pos_ += n;
  }
  void skip_bytes(std::uint64_t n, const Ctx& c) {
    need(n, c, "element data");
    pos_ += n;
  }
  std::string where(std::size_t mark) const { return "byte " + std::to_string(mark); }
  std::size_t last() const { return last_; }  // where the last value started

 private:
  template <class T>
  double load(const unsigned char* p) const {
    unsigned char u[sizeof(T)];
    std::memcpy(u, p, sizeof(T));
    if (swap_) std::reverse(u, u + sizeof(T));
    T v;
    std::memcpy(&v, u, sizeof(T));
    return static_cast<double>(v);
  }
  void need(std::uint64_t n, const Ctx& c, const char* what) const {
    if (b_.size() - pos_ < n)
      throw Error(name_, where(pos_), "file ends inside " + describe(c) + ": expected " + std::to_string(n) +
                                          " more bytes (" + what + "), " + std::to_string(b_.size() - pos_) + " left");
  }
  std::string_view b_;
  std::size_t pos_, last_ = 0;
  bool swap_;
  const std::string& name_;
};

class AsciiIn {
 public:
  AsciiIn(std::string_view b, std::size_t pos, std::size_t line, const std::string& name)
      : b_(b), pos_(pos), line_(line), name_(name) {}

  double value(Type t, const Ctx& c) {
    std::string_view tok = token(c, name_of(t));
    if (tok.size() > 1 && tok[0] == '+') tok.remove_prefix(1);  // from_chars takes no '+'
    const char* first = tok.data();
    const char* last = first + tok.size();
    if (is_int(t)) {
      long long v = 0;
      const auto r = std::from_chars(first, last, v);
      if (r.ec != std::errc() || r.ptr != last || double(v) < kTypeMin[int(t)] || double(v) > kTypeMax[int(t)])
        throw bad(c, t, tok);
      return double(v);
    }
    if (t == Type::F32) {
      float v = 0;
      const auto r = std::from_chars(first, last, v);
      if (r.ptr != last) throw bad(c, t, tok);
      if (r.ec == std::errc::result_out_of_range) return underflow(c, t, tok);
      if (r.ec != std::errc()) throw bad(c, t, tok);
      return v;
    }
    double v = 0;
    const auto r = std::from_chars(first, last, v);
    if (r.ptr != last) throw bad(c, t, tok);
    if (r.ec == std::errc::result_out_of_range) return underflow(c, t, tok);
    if (r.ec != std::errc()) throw bad(c, t, tok);
    return v;
  }
  void skip_items(std::uint64_t count, Type t, const Ctx& c) {
    for (std::uint64_t k = 0; k < count; ++k) value(t, c);  // each consumes >= 1 byte: bounded by the file
  }
  std::string where(std::size_t mark) const { return "line " + std::to_string(mark); }
  std::size_t last() const { return last_; }

 private:
  static bool space(char ch) { return ch == ' ' || ch == '\t' || ch == '\n' || ch == '\r' || ch == '\v' || ch == '\f'; }
  std::string_view token(const Ctx& c, const char* type) {
    while (pos_ < b_.size() && space(b_[pos_])) line_ += b_[pos_++] == '\n';
    if (pos_ >= b_.size()) throw Error(name_, where(line_), "file ends before " + describe(c) + " (" + type + ")");
    last_ = line_;
    const std::size_t start = pos_;
    while (pos_ < b_.size() && !space(b_[pos_])) ++pos_;
    return b_.substr(start, pos_ - start);
  }
  Error bad(const Ctx& c, Type t, std::string_view tok) const {
    return Error(name_, where(last_), "expected " + std::string(name_of(t)) + " for " + describe(c) + ", found " + quote_token(tok));
  }
  // from_chars reports both overflow and underflow as out of range; underflow is just a tiny number.
  double underflow(const Ctx& c, Type t, std::string_view tok) const {
    char* end = nullptr;
    const std::string s(tok);
    const double d = std::strtod(s.c_str(), &end);
    if (std::isfinite(d) && std::fabs(d) < 1.0) return t == Type::F32 ? double(float(d)) : d;
    throw Error(name_, where(last_), std::string(name_of(t)) + " out of range for " + describe(c) + ": " + quote_token(tok));
  }
  std::string_view b_;
  std::size_t pos_, line_, last_ = 0;
  const std::string& name_;
};

// Reads a list count as an unsigned number (negative counts are errors).
template <class In>
std::uint64_t read_count(In& in, const Prop& p, const Ctx& c, const std::string& name) {
  const double n = in.value(p.count_type, c);
  if (n < 0) throw Error(name, in.where(in.last()), "negative list count " + std::to_string(std::int64_t(n)) + " for " + describe(c));
  return std::uint64_t(n);
}

template <class In>
void skip_prop(In& in, const Prop& p, const Ctx& c, const std::string& name) {
  if (p.list) in.skip_items(read_count(in, p, c, name), p.type, c);
  else in.value(p.type, c);
}

// Narrows to float; a finite double beyond float's range is an error rather than a silent infinity.
template <class In>
float narrow(In& in, double v, const Ctx& c, const std::string& name) {
  if (std::isfinite(v) && std::fabs(v) > double(std::numeric_limits<float>::max()))
    throw Error(name, in.where(in.last()), describe(c) + " = " + std::to_string(v) + " is beyond float range");
  return static_cast<float>(v);
}

template <class In>
void read_vertices(In& in, const Element& e, const Plan& plan, Mesh& m, const std::string& name) {
  const Eigen::Index nv = Eigen::Index(e.count);
  m.V.resize(nv, 3);
  if (plan.colors) {
    m.C.resize(nv, 4);
    m.C.col(3).setOnes();  // opaque unless the file stores alpha
  }
  m.scalars.clear();
  for (const auto& s : plan.scalar_names) m.scalars.emplace_back(s, std::vector<float>(std::size_t(nv)));
  for (Eigen::Index i = 0; i < nv; ++i) {
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      const Prop& p = e.props[k];
      const Ctx c{&e, std::uint64_t(i), &p};
      const Role r = plan.vroles[k];
      if (p.list || r == Role::Skip) {
        skip_prop(in, p, c, name);
        continue;
      }
      const double v = in.value(p.type, c);
      if (r <= Role::Z) {
        const float f = narrow(in, v, c, name);
        if (!std::isfinite(f))
          throw Error(name, in.where(in.last()), "vertex " + std::to_string(i) + ": coordinate " + p.name + " is " +
                                                     (std::isnan(f) ? "NaN" : "infinite") + ", expected a finite number");
        m.V(i, int(r) - int(Role::X)) = f;
      } else if (r <= Role::A) {
        const float f = is_int(p.type) ? float(v) / plan.vdiv[k] : narrow(in, v, c, name);
        if (!std::isfinite(f)) throw Error(name, in.where(in.last()), describe(c) + " is not a finite colour value");
        m.C(i, int(r) - int(Role::R)) = f;
      } else {
        m.scalars[std::size_t(plan.vscalar[k])].second[std::size_t(i)] = narrow(in, v, c, name);
      }
    }
  }
}

template <class In>
void read_faces(In& in, const Element& e, const Plan& plan, std::int64_t nv, Mesh& m, const std::string& name) {
  std::vector<std::int32_t> tri;
  tri.reserve(std::size_t(e.count) * 3);  // e.count was checked against the file size
  std::array<std::int32_t, kMaxPolygonCorners> poly;
  for (std::uint64_t i = 0; i < e.count; ++i) {
    for (std::size_t k = 0; k < e.props.size(); ++k) {
      const Prop& p = e.props[k];
      const Ctx c{&e, i, &p};
      if (plan.froles[k] != Role::Indices) {
        skip_prop(in, p, c, name);
        continue;
      }
      const std::uint64_t n = read_count(in, p, c, name);
      if (n < 3 || n > kMaxPolygonCorners)
        throw Error(name, in.where(in.last()), "face " + std::to_string(i) + " has " + std::to_string(n) +
                                                   " corners, expected 3 to " + std::to_string(kMaxPolygonCorners));
      for (std::uint64_t j = 0; j < n; ++j) {
        const double v = in.value(p.type, c);
        if (v < 0 || v >= double(nv))
          throw Error(name, in.where(in.last()), "face " + std::to_string(i) + ": vertex index " +
                                                     std::to_string(std::int64_t(v)) + " outside [0, " + std::to_string(nv) + ")");
        poly[j] = std::int32_t(v);
      }
      for (std::uint64_t j = 1; j + 1 < n; ++j) {  // fan (0, j, j+1) keeps the polygon's orientation
        tri.push_back(poly[0]);
        tri.push_back(poly[j]);
        tri.push_back(poly[j + 1]);
      }
    }
  }
  m.F = Eigen::Map<const FaceMat>(tri.data(), Eigen::Index(tri.size() / 3), 3);
}

template <class In>
void read_body(In& in, const Header& h, const Plan& plan, Mesh& m, const std::string& name) {
  const std::int64_t nv = std::int64_t(h.elements[plan.vertex].count);
  m.V.resize(0, 3);
  m.F.resize(0, 3);
  for (std::size_t ei = 0; ei < h.elements.size(); ++ei) {
    const Element& e = h.elements[ei];
    if (e.props.empty() || e.count == 0) continue;
    if (int(ei) == plan.vertex) {
      read_vertices(in, e, plan, m, name);
    } else if (int(ei) == plan.face) {
      read_faces(in, e, plan, nv, m, name);
    } else {
      const bool fixed = std::none_of(e.props.begin(), e.props.end(), [](const Prop& p) { return p.list; });
      if constexpr (std::is_same_v<In, BinaryIn>) {
        if (fixed) {  // fixed-size rows of an unknown element: skip them in one step
          std::uint64_t row = 0;
          for (const Prop& p : e.props) row += size_of(p.type);
          in.skip_bytes(e.count * row, Ctx{&e, 0, &e.props[0]});  // fits: checked against the file size
          continue;
        }
      }
      for (std::uint64_t i = 0; i < e.count; ++i)
        for (const Prop& p : e.props) skip_prop(in, p, Ctx{&e, i, &p}, name);
    }
  }
}

// ---------------------------------------------------------------------------------------------------
// Writing

template <class T>
void put(std::string& buf, T v) {
  unsigned char u[sizeof(T)];
  std::memcpy(u, &v, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) std::reverse(u, u + sizeof(T));
  buf.append(reinterpret_cast<const char*>(u), sizeof(T));
}

std::uint8_t to_byte(float c) {
  if (!(c > 0.0f)) return 0;  // NaN lands here too
  if (c >= 1.0f) return 255;
  return std::uint8_t(std::lround(double(c) * 255.0));
}

bool reserved_name(const std::string& n) {
  static const char* names[] = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha", "r", "g", "b", "a"};
  return std::any_of(std::begin(names), std::end(names), [&](const char* s) { return n == s; });
}

}  // namespace

Mesh parse_ply(std::string_view bytes, const std::string& name) {
  const Header h = parse_header(bytes, name);
  const Plan plan = make_plan(h, name);
  check_counts_fit(h, plan, bytes.size(), name);
  Mesh m;
  m.comments = h.comments;
  if (h.format == Format::Ascii) {
    AsciiIn in(bytes, h.body, h.body_line, name);
    read_body(in, h, plan, m, name);
  } else {
    BinaryIn in(bytes, h.body, h.format == Format::BinaryBE, name);
    read_body(in, h, plan, m, name);
  }
  return m;
}

Mesh read_ply(const std::string& path) { return parse_ply(read_file(path), path); }

void write_ply(const std::string& path, const Mesh& m) {
  detail::check_mesh_writable(m, path);  // also rejects comments with line breaks
  for (std::size_t i = 0; i < m.scalars.size(); ++i) {
    const std::string& n = m.scalars[i].first;
    const bool bad_char = std::any_of(n.begin(), n.end(), [](unsigned char ch) { return ch <= 32 || ch >= 127; });
    if (n.empty() || bad_char) throw Error(path, "scalar " + quote_token(n), "name must be non-empty printable ASCII without spaces");
    if (reserved_name(n)) throw Error(path, "scalar " + n, "name is reserved for positions, normals or colours");
    for (std::size_t j = 0; j < i; ++j)
      if (m.scalars[j].first == n) throw Error(path, "scalar " + n, "name repeated");
  }

  std::string head = "ply\nformat binary_little_endian 1.0\n";
  for (const auto& c : m.comments) head += "comment " + c + "\n";
  head += "element vertex " + std::to_string(m.V.rows()) + "\n";
  head += "property float x\nproperty float y\nproperty float z\n";
  const bool colors = m.has_colors();
  if (colors) head += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n";
  for (const auto& s : m.scalars) head += "property float " + s.first + "\n";
  head += "element face " + std::to_string(m.F.rows()) + "\n";
  head += "property list uchar int vertex_indices\nend_header\n";

  BufferedAtomicFile f(path);
  std::string& buf = f.buffer();
  buf += head;
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    for (int k = 0; k < 3; ++k) put(buf, m.V(i, k));
    if (colors)
      for (int k = 0; k < 4; ++k) put(buf, to_byte(m.C(i, k)));
    for (const auto& s : m.scalars) put(buf, s.second[std::size_t(i)]);
    f.end_record();
  }
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    put(buf, std::uint8_t(3));
    for (int k = 0; k < 3; ++k) put(buf, m.F(j, k));
    f.end_record();
  }
  f.commit();
}

}  // namespace mneu
