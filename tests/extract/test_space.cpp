#include <doctest/doctest.h>

#include <algorithm>
#include <filesystem>

#include <Eigen/Geometry>

#include <mneu/mesh/ply.hpp>
#include <mneu/extract/space.hpp>

namespace test_space {  // each test file in its own namespace: the suites are unity builds

using namespace mneu;

TEST_CASE("a mesh written in world space reads back into NeuS space through its PLY comments") {
  Mesh m;
  m.V.resize(3, 3);
  m.V << 0.1f, 0.2f, 0.3f, -0.5f, 0.4f, 0.0f, 0.2f, -0.3f, 0.6f;
  m.F.resize(1, 3);
  m.F << 0, 1, 2;
  const Tensorf neus = m.V;
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix() * 3.0;
  S.block<3, 1>(0, 3) << 10, -4, 2.5;
  transform_mesh(m, S);
  tag_space(m, "world", S);
  // Vertex 0 in world = S * neus.
  const Eigen::Vector3d w = (S * Eigen::Vector4d(0.1, 0.2, 0.3, 1)).head<3>();
  CHECK(std::abs(m.V(0, 0) - w.x()) < 1e-5);
  const auto path = (std::filesystem::temp_directory_path() / "mneu_space.ply").string();
  write_ply(path, m);
  Mesh r = read_ply(path);
  CHECK(mesh_space(r, path) == "world");
  to_neus_space(r, Eigen::Matrix4d::Identity(), path);  // the mesh's own transform wins
  CHECK((r.V - neus).cwiseAbs().maxCoeff() < 1e-5f);
  std::filesystem::remove(path);
}

TEST_CASE("an unknown space in a PLY comment is an error naming the comment") {
  Mesh m;
  m.comments.push_back("mneu space martian");
  CHECK_THROWS_WITH(mesh_space(m, "x.ply"), doctest::Contains("martian"));
}

namespace {
// A small non-degenerate mesh in NeuS space, and a scale_mat with rotation, scale and translation.
Mesh small_mesh() {
  Mesh m;
  m.V.resize(4, 3);
  m.V << 0.1f, 0.2f, 0.3f, -0.5f, 0.4f, 0.0f, 0.2f, -0.3f, 0.6f, 0.0f, 0.0f, -0.7f;
  m.F.resize(2, 3);
  m.F << 0, 1, 2, 0, 2, 3;
  return m;
}
Eigen::Matrix4d test_scale_mat() {
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<3, 3>() = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0, 1, 1).normalized()).toRotationMatrix() * 2.0;
  S.block<3, 1>(0, 3) << 1.5, -2, 0.25;
  return S;
}
Eigen::Vector3d world_of(const Mesh& m, int v, const Eigen::Matrix4d& S) {
  return (S * Eigen::Vector4d(m.V(v, 0), m.V(v, 1), m.V(v, 2), 1.0)).head<3>();
}
}  // namespace

TEST_CASE("--up y writes x' = x, y' = z, z' = -y of the world coordinates and records 'mneu up y'") {
  const Mesh neus = small_mesh();
  const Eigen::Matrix4d S = test_scale_mat();
  Mesh m = neus;
  to_file_frame(m, "world", S, UpAxis::Y);
  for (int v = 0; v < 4; ++v) {
    const Eigen::Vector3d w = world_of(neus, v, S);
    CHECK(m.V(v, 0) == doctest::Approx(w.x()).epsilon(1e-6));
    CHECK(m.V(v, 1) == doctest::Approx(w.z()).epsilon(1e-6));
    CHECK(m.V(v, 2) == doctest::Approx(-w.y()).epsilon(1e-6));
  }
  CHECK(std::find(m.comments.begin(), m.comments.end(), "mneu up y") != m.comments.end());
  CHECK(mesh_up(m, "m") == UpAxis::Y);
  // A rotation: orthonormal with determinant +1.
  const Eigen::Matrix3d R = up_rotation(UpAxis::Y).topLeftCorner<3, 3>();
  CHECK((R * R.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-15);
  CHECK(R.determinant() == doctest::Approx(1.0));
  CHECK(up_rotation(UpAxis::Z) == Eigen::Matrix4d::Identity());
}

TEST_CASE("a mesh written with --up y and read back as y (comment or override) is unchanged") {
  const Mesh neus = small_mesh();
  const Eigen::Matrix4d S = test_scale_mat();
  Mesh m = neus;
  to_file_frame(m, "world", S, UpAxis::Y);
  const auto path = (std::filesystem::temp_directory_path() / "mneu_space_up_y.ply").string();
  write_ply(path, m);
  for (UpAxis up : {UpAxis::FromFile, UpAxis::Y}) {
    const Mesh r = read_user_mesh(path, Eigen::Matrix4d::Identity(), up);  // the file's scale_mat wins
    REQUIRE(r.V.rows() == 4);
    CHECK((r.V - neus.V).cwiseAbs().maxCoeff() < 1e-5f);
    CHECK((r.F.array() == neus.F.array()).all());
  }
  // The same in NeuS space (no scale_mat): only the axes change, and back exactly.
  Mesh n = neus;
  to_file_frame(n, "neus", S, UpAxis::Y);
  CHECK(n.V(1, 1) == neus.V(1, 2));
  CHECK(n.V(1, 2) == -neus.V(1, 1));
  to_neus_space(n, S, "n");
  CHECK((n.V.array() == neus.V.array()).all());
  std::filesystem::remove(path);
}

TEST_CASE("a mesh written with --up y and read as z differs by the documented rotation") {
  const Mesh neus = small_mesh();
  const Eigen::Matrix4d S = test_scale_mat();
  Mesh m = neus;
  to_file_frame(m, "world", S, UpAxis::Y);
  const auto path = (std::filesystem::temp_directory_path() / "mneu_space_up_z.ply").string();
  write_ply(path, m);
  const Mesh r = read_user_mesh(path, Eigen::Matrix4d::Identity(), UpAxis::Z);
  // Read as z-up, the world coordinates are R_y applied to the true ones: (x, z, -y).
  for (int v = 0; v < 4; ++v) {
    const Eigen::Vector3d truth = world_of(neus, v, S), got = world_of(r, v, S);
    CHECK(got.x() == doctest::Approx(truth.x()).epsilon(1e-5));
    CHECK(got.y() == doctest::Approx(truth.z()).epsilon(1e-5));
    CHECK(got.z() == doctest::Approx(-truth.y()).epsilon(1e-5));
  }
  std::filesystem::remove(path);
}

TEST_CASE("an unknown up axis in a comment, or a bad scale_mat comment, is an error naming the file and comment") {
  Mesh m = small_mesh();
  m.comments.push_back("mneu up x");
  CHECK_THROWS_WITH(mesh_up(m, "edited.ply"), doctest::Contains("edited.ply"));
  CHECK_THROWS_WITH(mesh_up(m, "edited.ply"), doctest::Contains("mneu up x"));
  CHECK_THROWS_WITH(to_neus_space(m, Eigen::Matrix4d::Identity(), "edited.ply", UpAxis::Z),
                    doctest::Contains("mneu up x"));
  Mesh s = small_mesh();
  s.comments = {"mneu space world", "mneu scale_mat 1 0 0"};
  CHECK_THROWS_WITH(to_neus_space(s, Eigen::Matrix4d::Identity(), "w.ply"), doctest::Contains("16 numbers"));
  Mesh u = small_mesh();
  u.comments = {"mneu space martian"};
  CHECK_THROWS_WITH(to_neus_space(u, Eigen::Matrix4d::Identity(), "u.ply"), doctest::Contains("u.ply"));
  CHECK_THROWS(parse_up_axis("x"));
  CHECK(parse_up_axis("y") == UpAxis::Y);
}

TEST_CASE("an untagged mesh is read as NeuS space unless the caller says world") {
  const Mesh neus = small_mesh();
  const Eigen::Matrix4d S = test_scale_mat();
  Mesh plain = neus;
  to_neus_space(plain, S, "plain");
  CHECK((plain.V.array() == neus.V.array()).all());
  // Exported by a tool that drops comments (Blender), in world coordinates: the model's scale_mat maps it.
  Mesh world = neus;
  transform_mesh(world, S);
  to_neus_space(world, S, "blender.ply", UpAxis::FromFile, MeshSpaceSel::World);
  CHECK((world.V - neus.V).cwiseAbs().maxCoeff() < 1e-5f);
}

}  // namespace test_space
