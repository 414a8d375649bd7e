// PLY reading and writing: the fixtures from Blender and MeshLab, hand-made variants of one mesh in
// every encoding, round trips, and hostile files (which must fail with an Error naming file and place).
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <unistd.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/ply.hpp>

namespace test_ply {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using mneu::Mesh;

namespace {

const std::string kMeshes = std::string(MNEU_TEST_DATA) + "/meshes/";

// A scratch directory removed at the end of each test; hostile files are made here because the
// fixture folder is read-only.
struct Scratch {
  fs::path dir;
  Scratch() {
    static int n = 0;
    dir = fs::temp_directory_path() / ("mneu_test_ply_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
    fs::create_directories(dir);
  }
  ~Scratch() { fs::remove_all(dir); }
  std::string put(const std::string& name, const std::string& bytes) const {
    const std::string p = (dir / name).string();
    mneu::write_file_atomic(p, bytes);
    return p;
  }
  std::string path(const std::string& name) const { return (dir / name).string(); }
};

using P3 = std::array<float, 3>;
using Tri = std::array<P3, 3>;

// The mesh every fixture describes (README): positions, triangles after the fan, RGBA bytes.
const std::vector<P3> kPos = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {2, 0, 0.5f}};
const std::vector<std::array<int, 3>> kTris = {{0, 1, 2}, {0, 2, 3}, {1, 4, 2}};
const std::vector<std::array<int, 4>> kRgba = {
    {255, 0, 0, 255}, {0, 255, 0, 255}, {0, 0, 255, 255}, {188, 188, 188, 255}, {231, 124, 89, 128}};

// A triangle rotated so that its smallest corner comes first: equal sets of these mean equal
// triangles with equal orientation, whatever the vertex numbering.
Tri canonical(Tri t) {
  const auto first = std::min_element(t.begin(), t.end()) - t.begin();
  std::rotate(t.begin(), t.begin() + first, t.end());
  return t;
}

std::vector<Tri> triangles_by_position(const Mesh& m) {
  std::vector<Tri> out;
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    Tri t;
    for (int k = 0; k < 3; ++k)
      for (int c = 0; c < 3; ++c) t[k][c] = m.V(m.F(j, k), c);
    out.push_back(canonical(t));
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<Tri> expected_triangles() {
  std::vector<Tri> out;
  for (const auto& t : kTris) out.push_back(canonical({kPos[t[0]], kPos[t[1]], kPos[t[2]]}));
  std::sort(out.begin(), out.end());
  return out;
}

int index_of(const Mesh& m, const P3& p) {
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (m.V(i, 0) == p[0] && m.V(i, 1) == p[1] && m.V(i, 2) == p[2]) return int(i);
  return -1;
}

// Expects reading `path` to throw mneu::Error naming the file and a place ("byte N" or "line N")
// whose detail mentions `what`.
void expect_error(const std::string& path, const std::string& what) {
  CAPTURE(path);
  try {
    mneu::read_ply(path);
    FAIL("no error for ", path);
  } catch (const mneu::Error& e) {
    CAPTURE(e.what());
    CHECK(e.file == path);
    CHECK(std::string(e.what()).find(path) != std::string::npos);
    CHECK((e.where.rfind("byte ", 0) == 0 || e.where.rfind("line ", 0) == 0));
    CHECK(e.detail.find(what) != std::string::npos);
  }
}

std::string header_of(const std::string& bytes) { return bytes.substr(0, bytes.find("end_header\n") + 11); }

// --- a hand-made mesh written in every encoding --------------------------------------------------
// The README mesh as a quad + triangle, with a double x, an int "flags" (skipped), a float scalar
// "quality", uchar colours without alpha, an unknown list on vertices, a face flag before the index
// list, `vertex_index` with short indices, an unknown float list on faces, and an unknown element
// between vertices and faces.
struct Value {
  const char* type;
  double v;
};

std::string encode(const std::string& format, const std::vector<std::vector<Value>>& rows) {
  std::string out;
  for (const auto& row : rows) {
    bool first = true;
    for (const Value& x : row) {
      const std::string t = x.type;
      if (format == "ascii") {
        char buf[64];
        if (t == "float" || t == "double") std::snprintf(buf, sizeof buf, "%.17g", x.v);
        else std::snprintf(buf, sizeof buf, "%lld", (long long)x.v);
        if (!first) out += ' ';
        out += buf;
        first = false;
        continue;
      }
      unsigned char u[8];
      std::size_t n = 0;
      auto store = [&](auto typed) {
        n = sizeof typed;
        std::memcpy(u, &typed, n);
      };
      if (t == "uchar") store(std::uint8_t(x.v));
      else if (t == "char") store(std::int8_t(x.v));
      else if (t == "short") store(std::int16_t(x.v));
      else if (t == "ushort") store(std::uint16_t(x.v));
      else if (t == "int") store(std::int32_t(x.v));
      else if (t == "uint") store(std::uint32_t(x.v));
      else if (t == "float") store(float(x.v));
      else store(double(x.v));
      if (format == "binary_big_endian") std::reverse(u, u + n);  // the test machine is little-endian
      out.append(reinterpret_cast<const char*>(u), n);
    }
    if (format == "ascii") out += "\n";
  }
  return out;
}

std::string variant(const std::string& format) {
  std::string h = "ply\nformat " + format + " 1.0\ncomment made by hand\nobj_info variant test\n";
  h += "element vertex 5\nproperty double x\nproperty float y\nproperty float z\nproperty int flags\n";
  h += "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty list uchar int junk\n";
  h += "property float quality\n";
  h += "element material 2\nproperty ushort id\nproperty list ushort float weights\n";
  h += "element face 2\nproperty uchar flag\nproperty list uchar short vertex_index\n";
  h += "property list uchar float texcoord\nend_header\n";
  std::vector<std::vector<Value>> rows;
  for (int i = 0; i < 5; ++i) {
    std::vector<Value> r = {{"double", kPos[i][0]}, {"float", kPos[i][1]}, {"float", kPos[i][2]}, {"int", -7.0 * i}};
    for (int c = 0; c < 3; ++c) r.push_back({"uchar", double(kRgba[i][c])});
    r.push_back({"uchar", double(i % 3)});
    for (int k = 0; k < i % 3; ++k) r.push_back({"int", 1000.0 + k});
    r.push_back({"float", 0.25 * i});
    rows.push_back(r);
  }
  rows.push_back({{"ushort", 1}, {"ushort", 2}, {"float", 0.5}, {"float", 1.5}});
  rows.push_back({{"ushort", 2}, {"ushort", 0}});
  rows.push_back({{"uchar", 9}, {"uchar", 4}, {"short", 0}, {"short", 1}, {"short", 2}, {"short", 3},
                  {"uchar", 2}, {"float", 0.1}, {"float", 0.2}});
  rows.push_back({{"uchar", 9}, {"uchar", 3}, {"short", 1}, {"short", 4}, {"short", 2}, {"uchar", 0}});
  return h + encode(format, rows);
}

void check_readme_geometry(const Mesh& m) {
  CHECK(m.V.rows() == 5);
  CHECK(m.F.rows() == 3);
  CHECK(triangles_by_position(m) == expected_triangles());
  // Orientation: the quad (z = 0) faces +z; the triangle 1-4-2 tilts towards -x but still faces up.
  const mneu::Tensorf N = mneu::face_normals(m);
  for (Eigen::Index j = 0; j < m.F.rows(); ++j) {
    const bool in_quad = m.V(m.F(j, 0), 2) == 0 && m.V(m.F(j, 1), 2) == 0 && m.V(m.F(j, 2), 2) == 0;
    if (in_quad) {
      CHECK(N(j, 2) == doctest::Approx(1.0));
    } else {
      CHECK(N(j, 0) == doctest::Approx(-1.0 / std::sqrt(5.0)));
      CHECK(N(j, 2) == doctest::Approx(2.0 / std::sqrt(5.0)));
    }
  }
}

void check_readme_colours(const Mesh& m, bool alpha_stored) {
  REQUIRE(m.has_colors());
  REQUIRE(m.C.cols() == 4);
  for (int i = 0; i < 5; ++i) {
    const int v = index_of(m, kPos[i]);
    REQUIRE(v >= 0);
    for (int c = 0; c < 3; ++c) CHECK(m.C(v, c) == float(kRgba[i][c]) / 255.0f);
    CHECK(m.C(v, 3) == (alpha_stored ? float(kRgba[i][3]) / 255.0f : 1.0f));
  }
}

}  // namespace

TEST_CASE("every PLY fixture reads as the README mesh: 5 vertices, the fan triangles, outward +z quad") {
  for (const char* f : {"blender34_colors_binary.ply", "blender34_colors_ascii.ply", "blender34_nocolor_binary.ply",
                        "meshlab2020_colors_binary.ply"}) {
    CAPTURE(f);
    const Mesh m = mneu::read_ply(kMeshes + f);
    check_readme_geometry(m);
    CHECK(m.scalars.empty());  // normals are not scalars
    mneu::validate_mesh(m, f);
  }
}

TEST_CASE("PLY fixture colours are the stored bytes / 255 with alpha; the colourless one has none") {
  check_readme_colours(mneu::read_ply(kMeshes + "blender34_colors_binary.ply"), true);
  check_readme_colours(mneu::read_ply(kMeshes + "blender34_colors_ascii.ply"), true);
  check_readme_colours(mneu::read_ply(kMeshes + "meshlab2020_colors_binary.ply"), true);
  const Mesh m = mneu::read_ply(kMeshes + "blender34_nocolor_binary.ply");
  CHECK_FALSE(m.has_colors());
  CHECK(m.C.rows() == 0);
}

TEST_CASE("Blender's ascii and binary PLY read as identical meshes, comments included") {
  const Mesh a = mneu::read_ply(kMeshes + "blender34_colors_ascii.ply");
  const Mesh b = mneu::read_ply(kMeshes + "blender34_colors_binary.ply");
  CHECK(a.V == b.V);
  CHECK(a.F == b.F);
  CHECK(a.C == b.C);
  CHECK(a.comments == b.comments);
  CHECK(a.comments == std::vector<std::string>{"Created by Blender 3.4.1 - www.blender.org"});
  CHECK(mneu::read_ply(kMeshes + "meshlab2020_colors_binary.ply").comments == std::vector<std::string>{"VCGLIB generated"});
}

TEST_CASE("little-endian, big-endian and ascii encodings of one mesh read the same") {
  const Mesh le = mneu::parse_ply(variant("binary_little_endian"), "le.ply");
  const Mesh be = mneu::parse_ply(variant("binary_big_endian"), "be.ply");
  const Mesh as = mneu::parse_ply(variant("ascii"), "ascii.ply");
  check_readme_geometry(le);
  check_readme_colours(le, /*alpha_stored=*/false);
  for (const Mesh* m : {&be, &as}) {
    CHECK(m->V == le.V);
    CHECK(m->F == le.F);
    CHECK(m->C == le.C);
    CHECK(m->scalars == le.scalars);
    CHECK(m->comments == le.comments);
  }
  // Windows line ends in the header (and in an ascii body) change nothing.
  auto crlf = [](const std::string& t, std::size_t upto) {
    std::string out;
    for (std::size_t i = 0; i < t.size(); ++i) {
      if (t[i] == '\n' && i < upto) out += '\r';
      out += t[i];
    }
    return out;
  };
  const std::string le_bytes = variant("binary_little_endian"), ascii_bytes = variant("ascii");
  const Mesh le_crlf = mneu::parse_ply(crlf(le_bytes, header_of(le_bytes).size()), "crlf.ply");
  const Mesh as_crlf = mneu::parse_ply(crlf(ascii_bytes, ascii_bytes.size()), "crlf_ascii.ply");
  for (const Mesh* m : {&le_crlf, &as_crlf}) {
    CHECK(m->V == le.V);
    CHECK(m->F == le.F);
    CHECK(m->C == le.C);
    CHECK(m->comments == le.comments);
  }
  // Only the float extra becomes a scalar; the int one and the lists are skipped.
  REQUIRE(le.scalars.size() == 1);
  CHECK(le.scalars[0].first == "quality");
  CHECK(le.scalars[0].second == std::vector<float>{0, 0.25f, 0.5f, 0.75f, 1.0f});
  CHECK(le.comments == std::vector<std::string>{"made by hand", "variant test"});
}

TEST_CASE("PLY polygons become a fan that keeps orientation; colours by r g b a and floats; no faces is a point set") {
  const std::string ascii =
      "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
      "property float r\nproperty float g\nproperty float b\nproperty float a\n"
      "element face 1\nproperty list uchar uint vertex_indices\nend_header\n"
      "0 0 0 0.1 0.2 0.3 0.4\n1 0 0 0 0 0 0\n2 1 0 0 0 0 0\n1 2 0 0 0 0 0\n0 1 0 1 1 1 1\n5 0 1 2 3 4\n";
  const Mesh m = mneu::parse_ply(ascii, "pentagon.ply");
  CHECK(m.F == (mneu::FaceMat(3, 3) << 0, 1, 2, 0, 2, 3, 0, 3, 4).finished());
  CHECK(m.C.row(0) == Eigen::RowVector4f(0.1f, 0.2f, 0.3f, 0.4f));
  const mneu::Tensorf N = mneu::face_normals(m);
  for (int j = 0; j < 3; ++j) CHECK(N(j, 2) == 1.0f);

  const std::string ushort_colours =
      "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\n"
      "property ushort red\nproperty ushort green\nproperty ushort blue\nend_header\n1 2 3 65535 0 32768\n";
  const Mesh p = mneu::parse_ply(ushort_colours, "points.ply");
  CHECK(p.F.rows() == 0);
  CHECK(p.C.row(0) == Eigen::RowVector4f(1.0f, 0.0f, 32768.0f / 65535.0f, 1.0f));
}

TEST_CASE("write_ply then read_ply gives the same mesh: positions bitwise, faces, colours, scalars, comments") {
  Scratch s;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> coord(-3.0f, 3.0f);
  std::uniform_int_distribution<int> byte(0, 255), vert(0, 99);
  Mesh m;
  m.V.resize(100, 3);
  m.C.resize(100, 4);
  for (int i = 0; i < 100; ++i) {
    for (int k = 0; k < 3; ++k) m.V(i, k) = coord(rng);
    for (int k = 0; k < 4; ++k) m.C(i, k) = float(byte(rng)) / 255.0f;
  }
  m.V(0, 0) = 1e-30f;  // tiny and large values survive bit for bit
  m.V(1, 1) = -3e30f;
  m.F.resize(150, 3);
  for (int j = 0; j < 150; ++j) m.F.row(j) << vert(rng), vert(rng), vert(rng);
  std::vector<float> views(100), grad(100);
  for (int i = 0; i < 100; ++i) views[i] = float(i % 7), grad[i] = coord(rng);
  m.scalars = {{"views", views}, {"grad_mag", grad}};
  m.comments = {"mneu test", "", "  spaced  "};

  const std::string path = s.path("round.ply");
  mneu::write_ply(path, m);
  const Mesh r = mneu::read_ply(path);
  REQUIRE(r.V.rows() == 100);
  CHECK(std::memcmp(r.V.data(), m.V.data(), sizeof(float) * 300) == 0);
  CHECK(r.F == m.F);
  CHECK(r.C == m.C);  // byte-valued colours come back exactly
  CHECK(r.scalars == m.scalars);
  CHECK(r.comments == m.comments);

  // The header is MeshLab's layout; nothing but the file is left in the directory (atomic write).
  const std::string bytes = mneu::read_file(path);
  CHECK(header_of(bytes) ==
        "ply\nformat binary_little_endian 1.0\ncomment mneu test\ncomment \ncomment   spaced  \n"
        "element vertex 100\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
        "property float views\nproperty float grad_mag\nelement face 150\n"
        "property list uchar int vertex_indices\nend_header\n");
  CHECK(bytes.size() == header_of(bytes).size() + 100 * (12 + 4 + 8) + 150 * 13);
  CHECK(std::distance(fs::directory_iterator(s.dir), fs::directory_iterator()) == 1);
}

TEST_CASE("write_ply quantises colours as round(clamp(c,0,1)*255) and a colourless mesh stays colourless") {
  Scratch s;
  Mesh m;
  m.V = mneu::Tensorf::Zero(6, 3);
  for (int i = 0; i < 6; ++i) m.V(i, 0) = float(i);
  m.C.resize(6, 4);
  const float in[6] = {-0.5f, 0.0f, 0.25f, 0.5f, 0.7f, 2.0f};
  for (int i = 0; i < 6; ++i) m.C.row(i).setConstant(in[i]);
  mneu::write_ply(s.path("q.ply"), m);
  const Mesh r = mneu::read_ply(s.path("q.ply"));
  const int expect[6] = {0, 0, 64, 128, 178, 255};  // 0.7f * 255 = 178.49999
  for (int i = 0; i < 6; ++i) {
    CHECK(r.C(i, 0) == float(expect[i]) / 255.0f);
    if (in[i] >= 0 && in[i] <= 1) CHECK(std::fabs(r.C(i, 0) - in[i]) <= 0.5f / 255.0f + 1e-7f);
  }
  m.C.resize(0, 4);
  mneu::write_ply(s.path("n.ply"), m);
  CHECK_FALSE(mneu::read_ply(s.path("n.ply")).has_colors());
  CHECK(mneu::read_ply(s.path("n.ply")).F.rows() == 0);
}

TEST_CASE("write_ply refuses meshes it could not write back faithfully") {
  Scratch s;
  Mesh m = mneu::read_ply(kMeshes + "meshlab2020_colors_binary.ply");
  Mesh bad = m;
  bad.comments = {"two\nlines"};
  CHECK_THROWS_AS(mneu::write_ply(s.path("a.ply"), bad), mneu::Error);
  bad = m;
  bad.scalars = {{"red", std::vector<float>(5)}};
  CHECK_THROWS_AS(mneu::write_ply(s.path("b.ply"), bad), mneu::Error);
  bad.scalars = {{"my value", std::vector<float>(5)}};
  CHECK_THROWS_AS(mneu::write_ply(s.path("c.ply"), bad), mneu::Error);
  bad = m;
  bad.F(0, 0) = 5;
  CHECK_THROWS_AS(mneu::write_ply(s.path("d.ply"), bad), mneu::Error);
  CHECK(fs::is_empty(s.dir));  // a refused write leaves nothing behind
}

TEST_CASE("a PLY header promising 10^9 vertices on a tiny file is rejected before allocating") {
  Scratch s;
  const std::string body(24, '\0');
  for (const char* fmt : {"binary_little_endian", "ascii"}) {
    const std::string p = s.put(std::string(fmt) + ".ply",
                                "ply\nformat " + std::string(fmt) + " 1.0\nelement vertex 1000000000\nproperty float x\n"
                                "property float y\nproperty float z\nelement face 0\n"
                                "property list uchar int vertex_indices\nend_header\n" + body);
    expect_error(p, "promises 1000000000");
  }
  // Counts whose byte total overflows 64 bits, and faces promised beyond the file.
  expect_error(s.put("overflow.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n"
                                     "property float y\nproperty float z\nelement junk 18446744073709551615\n"
                                     "property double a\nproperty double b\nend_header\n"),
               "promises");
  expect_error(s.put("faces.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 0\nproperty float x\n"
                                  "property float y\nproperty float z\nelement face 100\n"
                                  "property list uchar int vertex_indices\nend_header\n" + std::string(100, '\3')),
               "promises 100");
}

TEST_CASE("hostile PLY files throw mneu::Error naming the file and the byte or line") {
  Scratch s;
  const std::string bin = mneu::read_file(kMeshes + "blender34_colors_binary.ply");
  const std::string asc = mneu::read_file(kMeshes + "blender34_colors_ascii.ply");
  const std::string ml = mneu::read_file(kMeshes + "meshlab2020_colors_binary.ply");
  const std::size_t body = header_of(bin).size();  // vertices are 28 bytes: 6 floats + 4 bytes
  auto patched = [](std::string b, std::size_t at, const std::string& with) { return b.replace(at, with.size(), with); };
  auto replaced = [](std::string b, const std::string& from, const std::string& to) {
    return b.replace(b.find(from), from.size(), to);
  };

  expect_error(s.put("empty.ply", ""), "empty file");
  std::mt19937 rng(1);
  std::string noise(4096, '\0');
  for (char& c : noise) c = char(rng());
  expect_error(s.put("noise.ply", noise), "not a PLY file");
  expect_error(s.put("noise_after_header.ply", "ply\n" + noise), "");
  expect_error(s.put("format.ply", replaced(bin, "binary_little_endian", "binary_middle_endian")), "unknown format");
  expect_error(s.put("no_end.ply", header_of(bin).substr(0, body - 11)), "missing end_header");
  expect_error(s.put("no_x.ply", replaced(asc, "property float x\n", "property float w\n")), "no property 'x'");
  // Cut inside the quad's 4th index: the counts still fit (a face needs 13 bytes at least), the read runs out.
  expect_error(s.put("truncated.ply", bin.substr(0, bin.size() - 3)), "file ends");
  expect_error(s.put("truncated_vertex.ply", bin.substr(0, body + 60)), "promises 5");

  // Face problems, in binary (MeshLab writes signed int indices) and in ascii.
  const std::size_t last_face = ml.size() - 13;  // count byte + 3 ints
  expect_error(s.put("index_high.ply", patched(ml, last_face + 5, std::string("\5\0\0\0", 4))), "outside [0, 5)");
  expect_error(s.put("index_negative.ply", patched(ml, last_face + 5, "\xff\xff\xff\xff")), "vertex index -1");
  expect_error(s.put("index_high_ascii.ply", replaced(asc, "3 1 4 2", "3 1 5 2")), "outside [0, 5)");
  expect_error(s.put("index_negative_ascii.ply", replaced(asc, "3 1 4 2", "3 1 -4 2")), "found '-4'");
  expect_error(s.put("count0.ply", patched(bin, body + 5 * 28, std::string(1, '\0'))), "0 corners");
  // 255 corners: the next quad and triangle bytes read as indices until one is out of range (0x103).
  expect_error(s.put("count255.ply", patched(bin, body + 5 * 28, "\xff")), "vertex index 259");
  expect_error(s.put("count2_ascii.ply", replaced(asc, "3 1 4 2", "2 1 4")), "2 corners");
  expect_error(s.put("count1001.ply", replaced(replaced(asc, "list uchar uint", "list ushort uint"), "3 1 4 2", "1001 1 4 2")),
               "1001 corners");

  // Non-finite and non-numeric values.
  const std::string nan_bits("\x00\x00\xc0\x7f", 4);
  expect_error(s.put("nan.ply", patched(bin, body + 2 * 28 + 4, nan_bits)), "NaN");
  expect_error(s.put("nan_ascii.ply", replaced(asc, "1.000000 1.000000 0.000000", "1.000000 nan 0.000000")), "NaN");
  expect_error(s.put("inf_ascii.ply", replaced(asc, "1.000000 1.000000 0.000000", "1.000000 1.0 -inf")), "infinite");
  expect_error(s.put("token.ply", replaced(asc, "1.000000 1.000000 0.000000", "1.000000 1.0abc 0.000000")), "found '1.0abc'");
  expect_error(s.put("colour_range.ply", replaced(asc, "188 188 188", "188 300 188")), "expected uchar");
  expect_error(s.put("short_ascii.ply", asc.substr(0, asc.size() - 4)), "file ends");
}

TEST_CASE("PLY errors point at the exact byte or line of the fault") {
  const std::string bin = mneu::read_file(kMeshes + "blender34_colors_binary.ply");
  const std::size_t body = header_of(bin).size();
  std::string b = bin;
  std::memcpy(&b[body + 2 * 28 + 4], "\x00\x00\xc0\x7f", 4);  // vertex 2, y
  try {
    mneu::parse_ply(b, "f.ply");
    FAIL("no error");
  } catch (const mneu::Error& e) {
    CHECK(e.where == "byte " + std::to_string(body + 2 * 28 + 4));
    CHECK(e.detail.find("vertex 2") != std::string::npos);
  }
  std::string a = mneu::read_file(kMeshes + "blender34_colors_ascii.ply");
  a.replace(a.find("3 1 4 2"), 7, "3 1 4 x");  // 17 header lines, 5 vertices, the quad, then this: line 24
  try {
    mneu::parse_ply(a, "a.ply");
    FAIL("no error");
  } catch (const mneu::Error& e) {
    CHECK(e.where == "line 24");
  }
}

TEST_CASE("randomly corrupted PLY files either read or throw mneu::Error with a position, never crash") {
  std::vector<std::string> seeds = {mneu::read_file(kMeshes + "blender34_colors_binary.ply"),
                                    mneu::read_file(kMeshes + "blender34_colors_ascii.ply"),
                                    variant("binary_big_endian"), variant("ascii")};
  std::mt19937 rng(12345);
  int read_ok = 0, errors = 0;
  for (int iter = 0; iter < 4000; ++iter) {
    std::string b = seeds[std::size_t(iter) % seeds.size()];
    const int edits = 1 + int(rng() % 4);
    for (int k = 0; k < edits; ++k) {
      const std::size_t at = rng() % b.size();
      switch (rng() % 4) {
        case 0: b[at] = char(rng()); break;                                      // any byte
        case 1: b[at] = "0123456789 \n-.e"[rng() % 16]; break;                   // plausible ascii
        case 2: b.resize(at); break;                                             // truncation
        default: b.insert(at, 1 + rng() % 3, char(rng())); break;               // insertion
      }
      if (b.empty()) b.push_back('p');
    }
    try {
      const Mesh m = mneu::parse_ply(b, "fuzz.ply");
      ++read_ok;
      for (Eigen::Index i = 0; i < m.V.size(); ++i) REQUIRE(std::isfinite(m.V.data()[i]));
      for (Eigen::Index i = 0; i < m.F.size(); ++i) REQUIRE((m.F.data()[i] >= 0 && m.F.data()[i] < m.V.rows()));
    } catch (const mneu::Error& e) {
      ++errors;
      REQUIRE(e.file == "fuzz.ply");
      REQUIRE((e.where.rfind("byte ", 0) == 0 || e.where.rfind("line ", 0) == 0));
    }
  }
  CHECK(errors > 1000);  // the mutations do bite
  CHECK(read_ok > 0);
}

}  // namespace test_ply
