// mneu motion: renders a posed mesh's pose, refuses bad meshes with exit 1 and writes nothing then.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <Eigen/Geometry>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include <mneu/core/image.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/mesh/ply.hpp>

namespace test_cli_motion {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;

namespace {

fs::path tmpdir() { return test_fixtures::suite_dir("cli_motion"); }

const std::string kModel = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";

// The fixture model's mesh, extracted once per run of the test binary.
std::string source_mesh() {
  const std::string src = (tmpdir() / "source.ply").string();
  static bool done = false;
  if (!done) {
    fs::remove(src);
    REQUIRE(run_cli("extract " + kModel + " -o " + src + " --res 32 -q").status == 0);
    done = true;
  }
  return src;
}

std::string write_rotated(const std::string& src, const std::string& name, double angle) {
  mneu::Mesh m = mneu::read_ply(src);
  const Eigen::Matrix3f R = Eigen::AngleAxisf(float(angle), Eigen::Vector3f::UnitZ()).toRotationMatrix();
  for (Eigen::Index i = 0; i < m.V.rows(); ++i) m.V.row(i) = (R * m.V.row(i).transpose()).transpose();
  const std::string out = (tmpdir() / name).string();
  fs::remove(out);
  mneu::write_ply(out, m);
  return out;
}

std::string write_text(const std::string& name, const std::string& text) {
  const std::string p = (tmpdir() / name).string();
  std::ofstream(p) << text;
  return p;
}

const char* kTetHeader = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                         "element face 4\nproperty list uchar int vertex_indices\nend_header\n";
const char* kTetFaces = "3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";

const std::string kRender = " --orbit 1 --size 24x24 --samples 16 --importance 16";

}  // namespace

TEST_CASE("mneu motion renders a posed mesh's pose and a sequence of poses") {
  const std::string src = source_mesh();
  const std::string p1 = write_rotated(src, "posed_1.ply", 0.3), p2 = write_rotated(src, "posed_2.ply", 0.6);
  const fs::path out = tmpdir() / "one";
  fs::remove_all(out);
  auto r = run_cli("motion " + kModel + " --source " + src + " --target " + p1 + " -o " + out.string() + kRender);
  CHECK(r.status == 0);
  REQUIRE(fs::exists(out / "view_000.png"));
  const mneu::Image8 img = mneu::read_png((out / "view_000.png").string());
  CHECK(img.width == 24);
  CHECK(img.height == 24);
  // A second run refuses to overwrite, and passes with --force.
  CHECK(run_cli("motion " + kModel + " --source " + src + " --target " + p1 + " -o " + out.string() + kRender).status == 1);
  CHECK(run_cli("motion " + kModel + " --source " + src + " --target " + p1 + " -o " + out.string() + kRender + " --force")
            .status == 0);
  const fs::path seq = tmpdir() / "seq";
  fs::remove_all(seq);
  r = run_cli("motion " + kModel + " --source " + src + " --sequence '" + (tmpdir() / "posed_*.ply").string() + "' -o " +
              seq.string() + kRender);
  CHECK(r.status == 0);
  CHECK(fs::exists(seq / "frame_0000" / "view_000.png"));
  CHECK(fs::exists(seq / "frame_0001" / "view_000.png"));
  CHECK_FALSE(fs::exists(seq / "frame_0002"));
}

TEST_CASE("mneu motion refuses meshes of another topology, NaN vertices and empty meshes: exit 1, nothing written") {
  const std::string src = source_mesh();
  mneu::Mesh m = mneu::read_ply(src);
  m.F.conservativeResize(m.F.rows() - 1, 3);
  const std::string fewer = (tmpdir() / "fewer_faces.ply").string();
  fs::remove(fewer);
  mneu::write_ply(fewer, m);
  const std::string tet = write_text("tet.ply", std::string(kTetHeader) + "0 0 0\n1 0 0\n0 1 0\n0 0 1\n" + kTetFaces);
  const std::string tet_swapped =
      write_text("tet_swapped.ply", std::string(kTetHeader) + "0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 3 2\n3 1 2 3\n");
  const std::string tet_nan = write_text("tet_nan.ply", std::string(kTetHeader) + "0 0 0\n1 0 0\nnan 1 0\n0 0 1\n" + kTetFaces);
  const std::string empty = write_text("empty.ply", "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                                                    "property float y\nproperty float z\nelement face 0\n"
                                                    "property list uchar int vertex_indices\nend_header\n");
  struct Case {
    std::string source, target, expect;
  };
  for (const Case& c : {Case{src, fewer, "faces"}, Case{tet, tet_swapped, "face 0"}, Case{tet, tet_nan, "vertex 2"},
                        Case{tet, empty, "empty.ply"}, Case{empty, tet, "empty.ply"}}) {
    const fs::path out = tmpdir() / "bad";
    fs::remove_all(out);
    const auto r = run_cli("motion " + kModel + " --source " + c.source + " --target " + c.target + " -o " + out.string() + kRender);
    INFO(r.out);
    CHECK(r.status == 1);
    CHECK(r.out.find(c.expect) != std::string::npos);
    CHECK_FALSE(fs::exists(out));
  }
  // Bad usage: exit 2.
  CHECK(run_cli("motion " + kModel + " --source " + src + " -o " + (tmpdir() / "u").string() + kRender).status == 2);
  CHECK(run_cli("motion " + kModel + " --source " + src + " --target " + src + " -o " + (tmpdir() / "u").string()).status == 2);
}

}  // namespace test_cli_motion
