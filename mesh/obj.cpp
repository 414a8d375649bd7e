#include <mneu/mesh/obj.hpp>

#include <cctype>
#include <charconv>
#include <cmath>
#include <sstream>
#include <vector>

// Debian's libtinyobjloader-dev ships the implementation compiled (libtinyobjloader.so, linked through
// tinyobjloader::tinyobjloader), so TINYOBJLOADER_IMPLEMENTATION must not be defined anywhere.
#include <tiny_obj_loader.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>

namespace mneu {

namespace {

// tinyobjloader stores a face's corner count in an unsigned char.
constexpr std::size_t kTinyObjMaxCorners = 255;

bool blank(char c) { return c == ' ' || c == '\t'; }  // tinyobjloader's IS_SPACE: keep the two in step

// Whitespace-separated tokens of a statement's arguments, up to a trailing '#' comment when
// `comments` (tinyobjloader ignores one after a vertex, but fails on one after a face).
// Fills `out` (reused across lines, so a large file costs no allocation per line).
void args(std::string_view s, bool comments, std::vector<std::string_view>& out) {
  out.clear();
  std::size_t i = 0;
  while (i < s.size()) {
    while (i < s.size() && (blank(s[i]) || s[i] == '\r')) ++i;
    if (comments && i < s.size() && s[i] == '#') break;
    const std::size_t b = i;
    while (i < s.size() && !blank(s[i]) && s[i] != '\r') ++i;
    if (i > b) out.push_back(s.substr(b, i - b));
  }
}

bool parse_float(std::string_view tok, float& v) {
  if (tok.size() > 1 && tok[0] == '+') tok.remove_prefix(1);
  const auto r = std::from_chars(tok.data(), tok.data() + tok.size(), v);
  if (r.ptr != tok.data() + tok.size()) return false;
  if (r.ec == std::errc::result_out_of_range) {  // underflow is a tiny number, overflow an error
    const double d = std::strtod(std::string(tok).c_str(), nullptr);
    if (!(std::fabs(d) < 1.0)) return false;
    v = float(d);
    return true;
  }
  return r.ec == std::errc();
}

// What the own pass over the text finds: positions and colours (correctly rounded), the comment
// block, and the line of every face statement for error messages.
struct Scan {
  std::vector<float> pos, col;
  bool colored = true;
  std::vector<std::size_t> face_lines;
  std::vector<std::string> comments;
};

Scan scan(std::string_view text, const std::string& name) {
  Scan s;
  bool leading = true;
  std::vector<std::string_view> a;
  std::size_t p = 0, line = 0;
  while (p < text.size()) {
    const std::size_t nl = text.find('\n', p);
    std::string_view l = text.substr(p, (nl == std::string_view::npos ? text.size() : nl) - p);
    p = nl == std::string_view::npos ? text.size() : nl + 1;
    ++line;
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    while (!l.empty() && blank(l.front())) l.remove_prefix(1);
    if (l.empty()) continue;
    const auto where = [line] { return "line " + std::to_string(line); };  // built only for an error
    if (l[0] == '#') {
      if (leading) s.comments.emplace_back(l.substr(l.size() > 1 && l[1] == ' ' ? 2 : 1));
      continue;
    }
    leading = false;
    if (l.size() < 2 || !blank(l[1])) continue;
    if (l[0] == 'v') {
      args(l.substr(2), true, a);
      if (a.size() != 3 && a.size() != 4 && a.size() != 6)
        throw Error(name, where(), "vertex has " + std::to_string(a.size()) + " numbers, expected 3 (x y z), 4 (x y z w) or 6 (x y z r g b)");
      float v[6];
      for (std::size_t k = 0; k < a.size(); ++k)
        if (!parse_float(a[k], v[k]) || !std::isfinite(v[k]))
          throw Error(name, where(), "vertex " + std::to_string(s.pos.size() / 3) + ": expected a finite number, found " + quote_token(a[k]));
      s.pos.insert(s.pos.end(), v, v + 3);
      if (a.size() == 6) s.col.insert(s.col.end(), v + 3, v + 6);
      else s.colored = false;
    } else if (l[0] == 'f') {
      args(l.substr(2), false, a);
      if (a.size() < 3 || a.size() > kTinyObjMaxCorners)
        throw Error(name, where(), "face has " + std::to_string(a.size()) + " corners, expected 3 to " + std::to_string(kTinyObjMaxCorners));
      for (const auto& t : a) {  // the vertex index, before any '/': tinyobjloader's atoi would accept junk
        int idx = 0;
        const auto r = std::from_chars(t.data(), t.data() + t.size(), idx);
        if (r.ec != std::errc() || (r.ptr != t.data() + t.size() && *r.ptr != '/') || idx == 0)
          throw Error(name, where(), "expected a non-zero vertex index (1-based, or negative relative), found " + quote_token(t));
      }
      s.face_lines.push_back(line);
    }
  }
  if (s.pos.empty()) s.colored = false;
  return s;
}

void put_float(std::string& buf, float v, bool fixed6) {
  char tmp[64];
  const auto r = fixed6 ? std::to_chars(tmp, tmp + sizeof tmp, v, std::chars_format::fixed, 6)
                        : std::to_chars(tmp, tmp + sizeof tmp, v);  // shortest round-trip form
  buf.push_back(' ');
  buf.append(tmp, r.ptr);
}

}  // namespace

Mesh parse_obj(std::string_view text, const std::string& name) {
  Scan s = scan(text, name);
  const std::int64_t nv = std::int64_t(s.pos.size() / 3);

  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warn, err;
  std::istringstream in{std::string(text)};
  // No material reader: `mtllib` is ignored. No triangulation: its quad split picks the shorter
  // diagonal, where the fan below is what the PLY reader does too.
  const bool ok = tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &in, nullptr,
                                   /*triangulate=*/false, /*default_vcols_fallback=*/false);
  if (!ok) {
    const auto at = err.find("line ");
    std::string where = "file";
    if (at != std::string::npos) {
      std::size_t e = at + 5;
      while (e < err.size() && std::isdigit(static_cast<unsigned char>(err[e]))) ++e;
      if (e > at + 5) where = err.substr(at, e - at);
    }
    while (!err.empty() && (err.back() == '\n' || err.back() == '.')) err.pop_back();
    throw Error(name, where, "tinyobjloader: " + err);
  }
  if (std::int64_t(attrib.vertices.size() / 3) != nv)
    throw Error(name, "file", "tinyobjloader found " + std::to_string(attrib.vertices.size() / 3) + " vertices where " +
                                  std::to_string(nv) + " 'v' lines were read (unusual line endings?)");

  Mesh m;
  m.comments = std::move(s.comments);
  m.V = Eigen::Map<const Tensor<float>>(s.pos.data(), nv, 3);
  if (s.colored) {
    m.C.resize(nv, 4);
    m.C.leftCols(3) = Eigen::Map<const Tensor<float>>(s.col.data(), nv, 3);
    m.C.col(3).setOnes();
  }

  std::size_t nfaces = 0;
  for (const auto& sh : shapes) nfaces += sh.mesh.num_face_vertices.size();
  const bool lines_known = nfaces == s.face_lines.size();  // faces come back in file order
  auto where = [&](std::size_t face) {  // built only for an error
    return lines_known ? "line " + std::to_string(s.face_lines[face]) : "face " + std::to_string(face);
  };
  std::vector<std::int32_t> tri;
  tri.reserve(3 * nfaces);
  std::size_t face = 0;
  for (const auto& sh : shapes) {
    std::size_t off = 0;
    for (const unsigned char n : sh.mesh.num_face_vertices) {
      if (n < 3 || off + n > sh.mesh.indices.size())
        throw Error(name, where(face), "face with " + std::to_string(n) + " corners does not match its index list");
      for (std::size_t k = 0; k < n; ++k) {
        const int v = sh.mesh.indices[off + k].vertex_index;
        if (v < 0 || v >= nv)
          throw Error(name, where(face), "corner " + std::to_string(k + 1) + " refers to vertex " + std::to_string(v + 1) +
                                             " (1-based, relative indices resolved), outside 1.." + std::to_string(nv));
      }
      for (std::size_t k = 1; k + 1 < n; ++k) {  // fan (0, k, k+1) keeps the polygon's orientation
        tri.push_back(sh.mesh.indices[off].vertex_index);
        tri.push_back(sh.mesh.indices[off + k].vertex_index);
        tri.push_back(sh.mesh.indices[off + k + 1].vertex_index);
      }
      off += n;
      ++face;
    }
  }
  if (nfaces != s.face_lines.size())
    throw Error(name, "file", "tinyobjloader returned " + std::to_string(nfaces) + " faces for " +
                                  std::to_string(s.face_lines.size()) + " 'f' lines");
  m.F = Eigen::Map<const FaceMat>(tri.data(), Eigen::Index(tri.size() / 3), 3);
  return m;
}

Mesh read_obj(const std::string& path) { return parse_obj(read_file(path), path); }

void write_obj(const std::string& path, const Mesh& m) {
  detail::check_mesh_writable(m, path);  // also rejects comments with line breaks

  BufferedAtomicFile f(path);
  std::string& buf = f.buffer();
  for (const auto& c : m.comments) buf += "# " + c + "\n";
  const bool colors = m.has_colors();
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) {
    buf += 'v';
    for (int k = 0; k < 3; ++k) put_float(buf, m.V(i, k), false);
    if (colors)
      for (int k = 0; k < 3; ++k) put_float(buf, m.C(i, k), true);
    buf += '\n';
    f.end_record();
  }
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    buf += 'f';
    for (int k = 0; k < 3; ++k) {
      char tmp[16];
      buf.push_back(' ');
      buf.append(tmp, std::to_chars(tmp, tmp + sizeof tmp, m.F(j, k) + 1).ptr);
    }
    buf += '\n';
    f.end_record();
  }
  f.commit();
}

}  // namespace mneu
