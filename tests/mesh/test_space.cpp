#include <doctest/doctest.h>

#include <filesystem>

#include <Eigen/Geometry>

#include "mesh/ply.hpp"
#include "mesh/space.hpp"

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
