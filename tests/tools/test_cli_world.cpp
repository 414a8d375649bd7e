// CLI checks of meshes in the user's world: world coordinates from a NeuS-format dataset's
// scale_mat through an edit round trip, --up axis conventions, clean-up options and bad input.
#include <doctest/doctest.h>

#include <Eigen/LU>
#include <filesystem>
#include <map>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include "neus_case.hpp"
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_cli_world {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {
fs::path tmpdir() { return test_fixtures::suite_dir("cli_world"); }
const std::string kCkpt = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";

// world = S * neus: scale 2.5, translated.
Eigen::Matrix4d world_mat() {
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<3, 3>() *= 2.5;
  S.block<3, 1>(0, 3) << 0.3, -1.0, 4.0;
  return S;
}

// A tiny NeuS/IDR dataset (cameras_sphere.npz with world_mat_i and scale_mat_i, image/, mask/).
void write_neus_dataset(const fs::path& dir, const Eigen::Matrix4d& S) { write_neus_case(dir, 3, 24, S, 100); }

std::string model_with_scale_mat() {
  const fs::path d = tmpdir();
  const std::string model = (d / "world_model.safetensors").string();
  if (!fs::exists(model)) {
    // The geometric-init sphere (the small preset) with the dataset's scale_mat, as `mneu train` sets it.
    write_neus_dataset(d / "ds", world_mat());
    const Dataset ds = read_dataset((d / "ds").string());
    REQUIRE((ds.scale_mat - world_mat()).norm() < 1e-12);
    ModelConfig cfg = ModelConfig::small();
    cfg.scale_mat = ds.scale_mat;
    save_model(NeusModel(cfg, 3), model);
  }
  return model;
}
}  // namespace

TEST_CASE("round trip: extract in world space, edit the PLY by a world offset, the edit lands where it was made") {
  const fs::path d = tmpdir();
  const std::string model = model_with_scale_mat();
  const std::string src = (d / "rt_src.ply").string(), tgt = (d / "rt_tgt.ply").string(),
                    edited = (d / "rt_edited.safetensors").string(), out = (d / "rt_out.ply").string();
  for (const auto& f : {src, tgt, edited, out}) fs::remove(f);
  REQUIRE(run_cli("extract " + model + " -o " + src + " --res 40 --keep largest -q").status == 0);
  Mesh m = read_ply(src);
  const Eigen::Matrix4d S = world_mat();
  {
    const std::string neus = (d / "rt_neus.ply").string();
    fs::remove(neus);
    REQUIRE(run_cli("extract " + model + " -o " + neus + " --res 40 --keep largest --space neus -q").status == 0);
    const Mesh n = read_ply(neus);
    REQUIRE(n.V.rows() == m.V.rows());
    double err = 0;
    for (Eigen::Index i = 0; i < n.V.rows(); ++i) {
      const Eigen::Vector4d w = S * Eigen::Vector4d(n.V(i, 0), n.V(i, 1), n.V(i, 2), 1.0);
      err = std::max(err, (w.head<3>() - m.V.row(i).transpose().cast<double>()).norm());
    }
    CHECK(err < 1e-5);  // world = scale_mat * neus, vertex by vertex
  }
  // The object's centre and radius in the world (the geometric-init sphere is not exactly centred).
  const Eigen::Vector3f t = m.V.colwise().mean().transpose();
  CHECK((t - S.block<3, 1>(0, 3).cast<float>()).norm() < 2.5f * 0.5f);
  const float R = ((m.V.rowwise() - t.transpose()).rowwise().norm()).maxCoeff();
  CHECK(R > 2.5f * 0.2f);
  CHECK(R < 2.5f * 1.0f);
  // The edit, in world coordinates: the top cap (height above the centre h > R/2) is raised, up to D at
  // the top, continuously.
  const float D = 0.3f * R, ztop = m.V.col(2).maxCoeff(), zbot = m.V.col(2).minCoeff();
  Mesh e = m;
  for (Eigen::Index i = 0; i < e.V.rows(); ++i) {
    const float h = (e.V(i, 2) - t.z()) / R;
    if (h > 0.5f) e.V(i, 2) += D * (h - 0.5f) / ((ztop - t.z()) / R - 0.5f);
  }
  // Three ways the edited mesh comes back: with mneu's comments (space world, scale_mat, up z); as
  // Blender's or MeshLab's exporters write it, without comments (it then takes the source's frame); and
  // without comments in y-up axes, (x, z, -y), with --up y.
  int variant = 0;
  SUBCASE("with mneu's comments") { variant = 0; }
  SUBCASE("without comments: the source's frame") { variant = 1; }
  SUBCASE("without comments, y-up axes, --up y") { variant = 2; }
  std::string extra;
  if (variant == 0) {
    write_ply(tgt, e);
  } else {
    Mesh bare = e;
    bare.comments.clear();
    if (variant == 2) {
      for (Eigen::Index i = 0; i < bare.V.rows(); ++i) bare.V.row(i) << e.V(i, 0), e.V(i, 2), -e.V(i, 1);
      extra = " --up y";
    }
    write_ply(tgt, bare);
  }
  CAPTURE(variant);
  const auto r = run_cli("edit " + model + " --source " + src + " --target " + tgt + " -o " + edited +
                         " --mode geometry --octree-depths 5,6 --iters-per-depth 30 -q" + extra);
  REQUIRE_MESSAGE(r.status == 0, r.out);
  REQUIRE(run_cli("extract " + edited + " -o " + out + " --res 40 --keep largest -q").status == 0);
  const Mesh o = read_ply(out);
  const float new_top = o.V.col(2).maxCoeff(), new_bot = o.V.col(2).minCoeff();
  MESSAGE("world top " << ztop << " -> " << new_top << " (target " << ztop + D << "), bottom " << zbot << " -> "
                       << new_bot);
  CHECK(new_top - ztop > 0.5f * D);      // the top rose most of the way
  CHECK(new_top - ztop < 1.3f * D);
  CHECK(std::abs(new_bot - zbot) < 0.2f * D);  // the bottom stayed
  // And the raised part sits over the same world x, y as in the edited mesh.
  const auto top_xy = [&](const Mesh& q) {
    const float top = q.V.col(2).maxCoeff();
    Eigen::Vector2f c = Eigen::Vector2f::Zero();
    int k = 0;
    for (Eigen::Index i = 0; i < q.V.rows(); ++i)
      if (q.V(i, 2) > top - 0.1f * R) {
        c += Eigen::Vector2f(q.V(i, 0), q.V(i, 1));
        ++k;
      }
    return Eigen::Vector2f(c / float(std::max(k, 1)));
  };
  CHECK((top_xy(o) - top_xy(e)).norm() < 0.1f * R);
}

TEST_CASE("mneu extract --up y writes (x, z, -y) of the z-up output and records it") {
  const fs::path d = tmpdir();
  const std::string model = model_with_scale_mat();
  const std::string z = (d / "up_z.ply").string(), y = (d / "up_y.ply").string();
  fs::remove(z);
  fs::remove(y);
  REQUIRE(run_cli("extract " + model + " -o " + z + " --res 24 -q").status == 0);
  REQUIRE(run_cli("extract " + model + " -o " + y + " --res 24 --up y -q").status == 0);
  const Mesh mz = read_ply(z), my = read_ply(y);
  REQUIRE(mz.V.rows() == my.V.rows());
  CHECK((mz.F.array() == my.F.array()).all());
  CHECK((my.V.col(0) - mz.V.col(0)).cwiseAbs().maxCoeff() < 1e-5f);
  CHECK((my.V.col(1) - mz.V.col(2)).cwiseAbs().maxCoeff() < 1e-5f);
  CHECK((my.V.col(2) + mz.V.col(1)).cwiseAbs().maxCoeff() < 1e-5f);
  CHECK(std::find(my.comments.begin(), my.comments.end(), "mneu up y") != my.comments.end());
  CHECK(std::find(mz.comments.begin(), mz.comments.end(), "mneu up z") != mz.comments.end());
  CHECK(run_cli("extract " + model + " -o " + (d / "up_x.ply").string() + " --res 24 --up x").status == 2);
}

TEST_CASE("mneu extract clean-up: --keep largest and --min-component drop whole components, the rest stays watertight") {
  const fs::path d = tmpdir();
  const std::string all = (d / "cl_all.ply").string(), big = (d / "cl_big.ply").string(),
                    mid = (d / "cl_mid.ply").string();
  for (const auto& f : {all, big, mid}) fs::remove(f);
  REQUIRE(run_cli("extract " + kCkpt + " -o " + all + " --res 48 -q").status == 0);
  const Mesh a = read_ply(all);
  std::int32_t count = 0;
  const std::vector<std::int32_t> label = face_components(a.F, &count);
  REQUIRE(count >= 3);  // this checkpoint's surface has a few pieces
  std::vector<std::int64_t> faces(std::size_t(count), 0);
  for (auto l : label) ++faces[std::size_t(l)];
  const std::int64_t largest = *std::max_element(faces.begin(), faces.end());
  REQUIRE(run_cli("extract " + kCkpt + " -o " + big + " --res 48 --keep largest -q").status == 0);
  const Mesh b = read_ply(big);
  const TopologyReport tb = topology_report(b.V, b.F);
  CHECK(tb.components == 1);
  CHECK(tb.watertight);
  CHECK(tb.unreferenced_vertices == 0);
  CHECK(b.F.rows() == largest);
  // --min-component N keeps exactly the components of at least N faces.
  std::vector<std::int64_t> sorted = faces;
  std::sort(sorted.begin(), sorted.end());
  const std::int64_t N = sorted[sorted.size() / 2] + 1;
  std::int64_t keep_faces = 0, keep_comps = 0;
  for (auto f : faces)
    if (f >= N) keep_faces += f, ++keep_comps;
  REQUIRE(run_cli("extract " + kCkpt + " -o " + mid + " --res 48 --min-component " + std::to_string(N) + " -q").status == 0);
  const Mesh c = read_ply(mid);
  const TopologyReport tc = topology_report(c.V, c.F);
  CHECK(tc.components == keep_comps);
  CHECK(c.F.rows() == keep_faces);
  CHECK(tc.watertight);
}

TEST_CASE("mneu extract rejects an empty or inverted crop box, and a crop that keeps nothing writes nothing") {
  const fs::path d = tmpdir();
  const std::string out = (d / "crop.ply").string();
  fs::remove(out);
  auto r = run_cli("extract " + kCkpt + " -o " + out + " --res 24 --crop 0,0,0,0,1,1");
  CHECK(r.status == 2);
  CHECK(r.out.find("empty") != std::string::npos);
  r = run_cli("extract " + kCkpt + " -o " + out + " --res 24 --crop 0,0,1,1,1,0");
  CHECK(r.status == 2);
  CHECK(r.out.find("inverted along z") != std::string::npos);
  r = run_cli("extract " + kCkpt + " -o " + out + " --res 24 --crop 0,0,0,1,1");
  CHECK(r.status == 2);
  r = run_cli("extract " + kCkpt + " -o " + out + " --res 24 --crop 5,5,5,6,6,6");
  CHECK(r.status == 1);
  CHECK(r.out.find("no component") != std::string::npos);
  CHECK_FALSE(fs::exists(out));
  // A box around part of the object keeps its components whole.
  REQUIRE(run_cli("extract " + kCkpt + " -o " + out + " --res 48 --crop -0.1,-0.3,-0.1,0.1,-0.1,0.1 -q").status == 0);
  const Mesh m = read_ply(out);
  CHECK(topology_report(m.V, m.F).watertight);
  CHECK(m.V.col(1).minCoeff() < -0.3f);  // beyond the box: the component was not cut
}

TEST_CASE("an unknown space or up axis in a PLY comment is an error naming the file and the comment") {
  const fs::path d = tmpdir();
  const std::string src = (d / "tag_src.ply").string();
  fs::remove(src);
  REQUIRE(run_cli("extract " + kCkpt + " -o " + src + " --res 24 -q").status == 0);
  for (const std::string bad : {"mneu space martian", "mneu up x"}) {
    Mesh m = read_ply(src);
    for (auto& c : m.comments) {
      if (c.rfind("mneu space ", 0) == 0 && bad.rfind("mneu space ", 0) == 0) c = bad;
      if (c.rfind("mneu up ", 0) == 0 && bad.rfind("mneu up ", 0) == 0) c = bad;
    }
    const std::string path = (d / "tag_bad.ply").string(), out = (d / "tag_out.ply").string();
    write_ply(path, m);
    fs::remove(out);
    const auto r = run_cli("extract " + kCkpt + " -o " + out + " --octree-depth 4 --octree-from " + path);
    CHECK(r.status == 1);
    CHECK(r.out.find(path) != std::string::npos);
    CHECK(r.out.find(bad) != std::string::npos);
    CHECK_FALSE(fs::exists(out));
  }
}

TEST_CASE("edit, motion and grad reject an unknown --up or --space as bad usage (exit 2)") {
  const fs::path d = tmpdir();
  const std::string src = (d / "usage_src.ply").string(), out = (d / "usage_out").string();
  fs::remove(src);
  REQUIRE(run_cli("extract " + kCkpt + " -o " + src + " --res 16 -q").status == 0);
  const std::string io = " --source " + src + " --target " + src;
  CHECK(run_cli("edit " + kCkpt + io + " -o " + out + ".safetensors --up x").status == 2);
  CHECK(run_cli("edit " + kCkpt + io + " -o " + out + ".safetensors --space mars").status == 2);
  CHECK(run_cli("grad " + kCkpt + io + " -o " + out + ".ply --up w").status == 2);
  CHECK(run_cli("motion " + kCkpt + io + " --orbit 1 -o " + out + " --up q").status == 2);
  CHECK_FALSE(fs::exists(out + ".safetensors"));
  CHECK_FALSE(fs::exists(out + ".ply"));
  CHECK_FALSE(fs::exists(out));
}

}  // namespace test_cli_world
