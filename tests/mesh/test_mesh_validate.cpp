// validate_mesh, the geometric helpers and read_mesh/write_mesh dispatch.
#include <doctest/doctest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>

#include <unistd.h>

#include <mneu/core/atomic_file.hpp>
#include <mneu/core/error.hpp>
#include <mneu/mesh/mesh.hpp>

namespace test_mesh_validate {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using mneu::Mesh;

namespace {

const std::string kMeshes = std::string(MNEU_TEST_DATA) + "/meshes/";

// The README mesh, numbered as in the README: quad 0-1-2-3 (as two triangles) and triangle 1-4-2.
Mesh readme_mesh() {
  Mesh m;
  m.V.resize(5, 3);
  m.V << 0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 2, 0, 0.5f;
  m.F.resize(3, 3);
  m.F << 0, 1, 2, 0, 2, 3, 1, 4, 2;
  return m;
}

// Expects validate_mesh to throw an Error for `name` at `where`.
void expect_invalid(const Mesh& m, const std::string& where, bool require_faces = true) {
  try {
    mneu::validate_mesh(m, "m.ply", require_faces);
    FAIL("accepted an invalid mesh, expected an error at ", where);
  } catch (const mneu::Error& e) {
    CAPTURE(e.what());
    CHECK(e.file == "m.ply");
    CHECK(e.where == where);
  }
}

}  // namespace

TEST_CASE("validate_mesh accepts a good mesh and rejects empty ones, NaN/Inf, bad indices and degenerate faces") {
  Mesh m = readme_mesh();
  CHECK_NOTHROW(mneu::validate_mesh(m, "m.ply"));

  expect_invalid(Mesh{}, "mesh");
  Mesh points = m;
  points.F.resize(0, 3);
  expect_invalid(points, "mesh");
  CHECK_NOTHROW(mneu::validate_mesh(points, "m.ply", /*require_faces=*/false));
  CHECK_NOTHROW(mneu::validate_mesh(Mesh{}, "m.ply", /*require_faces=*/false));

  Mesh bad = m;
  bad.V(3, 1) = std::numeric_limits<float>::quiet_NaN();
  expect_invalid(bad, "vertex 3");
  bad = m;
  bad.V(4, 2) = -std::numeric_limits<float>::infinity();
  expect_invalid(bad, "vertex 4");
  bad = m;
  bad.F(2, 1) = 5;
  expect_invalid(bad, "face 2");
  bad = m;
  bad.F(1, 0) = -1;
  expect_invalid(bad, "face 1");
  bad = m;
  bad.F(0, 2) = 0;
  expect_invalid(bad, "face 0");
  bad = m;
  bad.C = mneu::Tensorf::Ones(4, 4);
  expect_invalid(bad, "colours");
  bad = m;
  bad.scalars = {{"views", std::vector<float>(4)}};
  expect_invalid(bad, "scalar views");
}

TEST_CASE("face normals are unit and outward, vertex normals area-weighted, area sums the triangles") {
  const Mesh m = readme_mesh();
  const mneu::Tensorf FN = mneu::face_normals(m);
  CHECK(FN.row(0) == Eigen::RowVector3f(0, 0, 1));
  CHECK(FN.row(1) == Eigen::RowVector3f(0, 0, 1));
  CHECK(FN(2, 0) == doctest::Approx(-1 / std::sqrt(5.0)));
  CHECK(FN(2, 2) == doctest::Approx(2 / std::sqrt(5.0)));
  CHECK(mneu::mesh_area(m) == doctest::Approx(1.0 + 0.5 * std::sqrt(1.25)));

  // MeshLab stores exactly the area-weighted sums of cross products as its (unnormalised) normals
  // (0,0,2), (-0.5,0,2), (-0.5,0,3), (0,0,1), (-0.5,0,1): ours must point the same way.
  const std::string bytes = mneu::read_file(kMeshes + "meshlab2020_colors_binary.ply");
  const std::size_t body = bytes.find("end_header\n") + 11;
  const mneu::Tensorf VN = mneu::vertex_normals(m);
  for (int i = 0; i < 5; ++i) {
    float n[3];
    std::memcpy(n, bytes.data() + body + i * 28 + 12, sizeof n);  // after x y z (little-endian host)
    const double len = std::sqrt(double(n[0]) * n[0] + double(n[1]) * n[1] + double(n[2]) * n[2]);
    for (int k = 0; k < 3; ++k) CHECK(VN(i, k) == doctest::Approx(n[k] / len).epsilon(1e-6));
  }

  Mesh lonely = m;  // a vertex no face uses gets a zero normal, and a zero-area face a zero normal
  lonely.V.conservativeResize(6, 3);
  lonely.V.row(5) << 9, 9, 9;
  lonely.F.conservativeResize(4, 3);
  lonely.F.row(3) << 0, 1, 1;
  CHECK(mneu::vertex_normals(lonely).row(5).isZero());
  CHECK(mneu::face_normals(lonely).row(3).isZero());
}

TEST_CASE("read_mesh and write_mesh dispatch on the extension, case-insensitively, and refuse others") {
  const fs::path dir = fs::temp_directory_path() / ("mneu_test_dispatch_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const Mesh ply = mneu::read_mesh(kMeshes + "meshlab2020_colors_binary.ply");
  const Mesh obj = mneu::read_mesh(kMeshes + "meshlab2020_colors.obj");
  CHECK(ply.V == obj.V);
  CHECK(ply.F == obj.F);

  mneu::write_mesh((dir / "UP.PLY").string(), ply);
  mneu::write_mesh((dir / "Mixed.Obj").string(), ply);
  CHECK(mneu::read_file((dir / "UP.PLY").string()).rfind("ply\nformat binary_little_endian", 0) == 0);
  CHECK(mneu::read_file((dir / "Mixed.Obj").string()).rfind("# VCGLIB generated\nv 0 0 0 1.000000", 0) == 0);
  CHECK(mneu::read_mesh((dir / "UP.PLY").string()).F == ply.F);
  CHECK(mneu::read_mesh((dir / "Mixed.Obj").string()).F == ply.F);

  CHECK_THROWS_AS(mneu::write_mesh((dir / "m.stl").string(), ply), mneu::Error);
  CHECK_THROWS_AS(mneu::read_mesh((dir / "noext").string()), mneu::Error);
  CHECK_THROWS_AS(mneu::read_mesh((dir / "missing.ply").string()), mneu::Error);
  CHECK_FALSE(fs::exists(dir / "m.stl"));
  fs::remove_all(dir);
}

}  // namespace test_mesh_validate
