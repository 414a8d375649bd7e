// OBJ reading and writing: the Blender and MeshLab fixtures (raw axes, colours, no colours is not white),
// round trips, and malformed files.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include <unistd.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/obj.hpp>
#include <mneu/mesh/ply.hpp>

namespace test_obj {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using mneu::Mesh;

namespace {

const std::string kMeshes = std::string(MNEU_TEST_DATA) + "/meshes/";

struct Scratch {
  fs::path dir;
  Scratch() {
    static int n = 0;
    dir = fs::temp_directory_path() / ("mneu_test_obj_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
    fs::create_directories(dir);
  }
  ~Scratch() { fs::remove_all(dir); }
  std::string path(const std::string& name) const { return (dir / name).string(); }
};

using P3 = std::array<float, 3>;
using Tri = std::array<P3, 3>;

const std::vector<P3> kPos = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {2, 0, 0.5f}};
const std::vector<std::array<int, 3>> kTris = {{0, 1, 2}, {0, 2, 3}, {1, 4, 2}};
const std::vector<std::array<int, 3>> kRgb = {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}, {188, 188, 188}, {231, 124, 89}};

// Blender's OBJ exporter (forward -Z, up Y) writes Blender's (x, y, z) as (x, z, -y).
P3 blender_obj_axes(const P3& p) { return {p[0], p[2], -p[1]}; }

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
      for (int c = 0; c < 3; ++c) t[k][c] = m.V(m.F(j, k), c) + 0.0f;  // + 0.0f folds -0 into 0
    out.push_back(canonical(t));
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<Tri> expected_triangles(P3 (*axes)(const P3&)) {
  std::vector<Tri> out;
  for (const auto& t : kTris) {
    Tri r;
    for (int k = 0; k < 3; ++k) {
      r[k] = axes(kPos[t[k]]);
      for (float& c : r[k]) c += 0.0f;
    }
    out.push_back(canonical(r));
  }
  std::sort(out.begin(), out.end());
  return out;
}

P3 same_axes(const P3& p) { return p; }

int index_of(const Mesh& m, const P3& p) {
  for (Eigen::Index i = 0; i < m.V.rows(); ++i)
    if (m.V(i, 0) == p[0] && m.V(i, 1) == p[1] && m.V(i, 2) == p[2]) return int(i);
  return -1;
}

void check_colours(const Mesh& m, P3 (*axes)(const P3&), float tol) {
  REQUIRE(m.has_colors());
  for (int i = 0; i < 5; ++i) {
    const int v = index_of(m, axes(kPos[i]));
    REQUIRE(v >= 0);
    for (int c = 0; c < 3; ++c) CHECK(std::fabs(m.C(v, c) - float(kRgb[i][c]) / 255.0f) <= tol);
    CHECK(m.C(v, 3) == 1.0f);  // OBJ stores no alpha
  }
}

void expect_error(const std::string& text, const std::string& where, const std::string& what) {
  CAPTURE(text);
  try {
    mneu::parse_obj(text, "bad.obj");
    FAIL("no error");
  } catch (const mneu::Error& e) {
    CAPTURE(e.what());
    CHECK(e.file == "bad.obj");
    CHECK(e.where == where);
    CHECK(e.detail.find(what) != std::string::npos);
  }
}

}  // namespace

TEST_CASE("Blender's OBJ reads raw: y and z swapped with z negated, the quad facing +y") {
  for (const char* f : {"blender34_colors.obj", "blender34_nocolor.obj"}) {
    CAPTURE(f);
    const Mesh m = mneu::read_obj(kMeshes + f);
    CHECK(m.V.rows() == 5);
    CHECK(m.F.rows() == 3);
    CHECK(triangles_by_position(m) == expected_triangles(blender_obj_axes));
    CHECK(index_of(m, {1, 0, -1}) >= 0);  // (1,1,0) in Blender
    CHECK(index_of(m, {2, 0.5f, 0}) >= 0);  // (2,0,0.5) in Blender
    const mneu::Tensorf N = mneu::face_normals(m);
    int up = 0;
    for (Eigen::Index j = 0; j < N.rows(); ++j) up += N(j, 1) == 1.0f;
    CHECK(up == 2);  // the quad's two triangles: Blender's +z is OBJ's +y
    CHECK(m.comments == std::vector<std::string>{"Blender 3.4.1", "www.blender.org"});
  }
}

TEST_CASE("MeshLab's OBJ reads as the README mesh with 6-decimal colours") {
  const Mesh m = mneu::read_obj(kMeshes + "meshlab2020_colors.obj");
  CHECK(m.V.rows() == 5);
  CHECK(triangles_by_position(m) == expected_triangles(same_axes));
  check_colours(m, same_axes, 1e-6f);
  const mneu::Tensorf N = mneu::face_normals(m);
  CHECK(N(0, 2) == 1.0f);
  CHECK(N(1, 2) == 1.0f);
}

TEST_CASE("OBJ colours: Blender's 4 decimals are read as stored; a colourless OBJ is not white") {
  check_colours(mneu::read_obj(kMeshes + "blender34_colors.obj"), blender_obj_axes, 1e-4f);
  const Mesh m = mneu::read_obj(kMeshes + "blender34_nocolor.obj");
  CHECK_FALSE(m.has_colors());
  CHECK(m.C.rows() == 0);
  // A mix of coloured and colourless vertices has no colours either.
  CHECK_FALSE(mneu::parse_obj("v 0 0 0 1 1 1\nv 1 0 0\nv 0 1 0 1 1 1\nf 1 2 3\n", "mix.obj").has_colors());
}

TEST_CASE("Blender's OBJ and PLY exports agree once the OBJ axis change is undone") {
  const Mesh obj = mneu::read_obj(kMeshes + "blender34_colors.obj");
  const Mesh ply = mneu::read_ply(kMeshes + "blender34_colors_binary.ply");
  Mesh back = obj;
  for (Eigen::Index i = 0; i < back.V.rows(); ++i) {
    back.V(i, 1) = -obj.V(i, 2) + 0.0f;
    back.V(i, 2) = obj.V(i, 1);
  }
  CHECK(triangles_by_position(back) == triangles_by_position(ply));
}

TEST_CASE("write_obj then read_obj: positions bitwise, faces, colours to 6 decimals, comments; alpha and scalars dropped") {
  Scratch s;
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> coord(-50.0f, 50.0f), unit(0.0f, 1.0f);
  Mesh m;
  m.V.resize(64, 3);
  m.C.resize(64, 4);
  for (int i = 0; i < 64; ++i) {
    for (int k = 0; k < 3; ++k) m.V(i, k) = coord(rng);
    for (int k = 0; k < 4; ++k) m.C(i, k) = unit(rng);
  }
  m.V(0, 0) = 1.17549435e-38f;  // the smallest normal float survives too (denormals need FTZ off)
  m.V(0, 1) = -3.4028235e38f;
  m.F.resize(80, 3);
  for (int j = 0; j < 80; ++j) m.F.row(j) << int(rng() % 64), int(rng() % 64), int(rng() % 64);
  m.comments = {"mneu", "round trip"};
  m.scalars = {{"views", std::vector<float>(64, 2.0f)}};

  mneu::write_obj(s.path("r.obj"), m);
  const Mesh r = mneu::read_obj(s.path("r.obj"));
  REQUIRE(r.V.rows() == 64);
  CHECK(std::memcmp(r.V.data(), m.V.data(), sizeof(float) * 64 * 3) == 0);
  CHECK(r.F == m.F);
  REQUIRE(r.has_colors());
  CHECK((r.C.leftCols(3) - m.C.leftCols(3)).cwiseAbs().maxCoeff() <= 5e-7f + 1e-7f);
  CHECK(r.C.col(3).minCoeff() == 1.0f);
  CHECK(r.comments == m.comments);
  CHECK(r.scalars.empty());
  CHECK(std::distance(fs::directory_iterator(s.dir), fs::directory_iterator()) == 1);

  m.C.resize(0, 4);  // no colours stay no colours
  mneu::write_obj(s.path("n.obj"), m);
  CHECK(mneu::read_file(s.path("n.obj")).find("v ") != std::string::npos);
  CHECK_FALSE(mneu::read_obj(s.path("n.obj")).has_colors());
}

TEST_CASE("write_obj writes 'v x y z r g b' with 6-decimal colours and 1-based faces") {
  Scratch s;
  Mesh m = mneu::read_ply(kMeshes + "meshlab2020_colors_binary.ply");
  m.comments.clear();
  mneu::write_obj(s.path("m.obj"), m);
  const std::string t = mneu::read_file(s.path("m.obj"));
  CHECK(t.rfind("v 0 0 0 1.000000 0.000000 0.000000\nv 1 0 0 0.000000 1.000000 0.000000\n", 0) == 0);
  CHECK(t.find("v 0 1 0 0.737255 0.737255 0.737255\n") != std::string::npos);
  CHECK(t.find("v 2 0 0.5 0.905882 0.486275 0.349020\n") != std::string::npos);
  CHECK(t.find("f 1 2 3\nf 1 3 4\nf 2 5 3\n") != std::string::npos);
}

TEST_CASE("OBJ polygons become a fan that keeps orientation; relative indices and v/vt/vn forms work") {
  const Mesh m = mneu::parse_obj(
      "mtllib missing.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nusemtl none\n"
      "f 1/1/1 2/1/1 3/1/1 4/1/1\ng second\nf -4//1 -2//1 -1//1\n",
      "poly.obj");
  CHECK(m.F == (mneu::FaceMat(3, 3) << 0, 1, 2, 0, 2, 3, 0, 2, 3).finished());
  const Mesh w = mneu::parse_obj("# dos\r\nv 0 0 0 1 0 0\r\nv 1 0 0 0 1 0\r\nv 0 1 0 0 0 1\r\nf 1 2 3\r\n", "crlf.obj");
  CHECK(w.F == (mneu::FaceMat(1, 3) << 0, 1, 2).finished());
  CHECK(w.has_colors());
  CHECK(w.comments == std::vector<std::string>{"dos"});
}

TEST_CASE("malformed OBJ files throw mneu::Error naming the file and the line") {
  expect_error("v 0 0 0\nv 1 abc 0\n", "line 2", "found 'abc'");
  expect_error("v 0 0 0\nv nan 0 0\n", "line 2", "finite");
  expect_error("v 0 0 0\nv 1 0 inf\n", "line 2", "finite");
  expect_error("v 0 0\n", "line 1", "expected 3");
  expect_error("v 0 0 0 1 1\n", "line 1", "expected 3");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\n\nf 1 2 9\n", "line 5", "outside");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", "line 4", "non-zero");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n", "line 4", "outside");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf a b c\n", "line 4", "found 'a'");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n", "line 4", "2 corners");
  // tinyobjloader cannot parse a comment after a face; say so at the line rather than fail inside it.
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 # c\n", "line 4", "found '#'");
  expect_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999\n", "line 4", "found '99999999999'");
  std::string many = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf";
  for (int k = 0; k < 256; ++k) {
    many += ' ';
    many += std::to_string(1 + k % 3);
  }
  expect_error(many + "\n", "line 4", "256 corners");
  // Nothing to read is an empty mesh, not an error (validate_mesh decides whether that is acceptable).
  CHECK(mneu::parse_obj("", "empty.obj").V.rows() == 0);
}

TEST_CASE("randomly corrupted OBJ text either reads or throws mneu::Error, never crashes") {
  const std::string seed = mneu::read_file(kMeshes + "blender34_colors.obj");
  std::mt19937 rng(99);
  int errors = 0;
  for (int iter = 0; iter < 2000; ++iter) {
    std::string t = seed;
    for (int k = 0; k < 3; ++k) {
      const std::size_t at = rng() % t.size();
      t[at] = "0123456789 \n-./#vfe"[rng() % 20];
    }
    try {
      const Mesh m = mneu::parse_obj(t, "fuzz.obj");
      for (Eigen::Index i = 0; i < m.V.size(); ++i) REQUIRE(std::isfinite(m.V.data()[i]));
      for (Eigen::Index i = 0; i < m.F.size(); ++i) REQUIRE((m.F.data()[i] >= 0 && m.F.data()[i] < m.V.rows()));
    } catch (const mneu::Error& e) {
      ++errors;
      REQUIRE(e.file == "fuzz.obj");
      REQUIRE(!e.where.empty());
    }
  }
  CHECK(errors > 100);
}

}  // namespace test_obj
