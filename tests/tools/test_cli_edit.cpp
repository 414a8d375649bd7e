#include <doctest/doctest.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include <mneu/field/model.hpp>
#include <mneu/extract/extract.hpp>
#include <mneu/mesh/mesh.hpp>
#include <mneu/optim/geometry_edit.hpp>

namespace test_cli_edit {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

fs::path tmpdir() { return test_fixtures::suite_dir("cli_edit"); }

std::string bytes(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// A small model and its extracted (geometric-init) sphere, written once.
struct Fixture {
  fs::path dir = tmpdir(), model = dir / "m.safetensors", source = dir / "src.ply";
  Mesh src;
  Fixture() {
    NeusModel m(ModelConfig::small(), 3);
    if (!fs::exists(model)) save_model(m, model.string());
    const RegularGrid g = make_grid(14, Eigen::Vector3f::Constant(-1.f), Eigen::Vector3f::Constant(1.f));  // ~300 vertices: CI-sized
    const auto values = evaluate_grid(m, g);
    const auto r = marching_tets(g, values.data(), 0.f);
    src.V = r.V;
    src.F = r.F;
    src.C = Tensorf::Constant(src.V.rows(), 4, 0.5f);
    if (!fs::exists(source)) write_mesh(source.string(), src);
  }
};

void write_ascii_ply(const fs::path& p, const std::vector<std::array<float, 3>>& v, const std::vector<std::array<int, 3>>& f) {
  std::ofstream o(p);
  o << "ply\nformat ascii 1.0\nelement vertex " << v.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
    << "element face " << f.size() << "\nproperty list uchar int vertex_indices\nend_header\n";
  for (const auto& x : v) o << x[0] << " " << x[1] << " " << x[2] << "\n";
  for (const auto& x : f) o << "3 " << x[0] << " " << x[1] << " " << x[2] << "\n";
}

// Runs `mneu edit` expecting exit 1 with `needle` in the output, no output files, the model untouched.
void expect_refused(const Fixture& fx, const fs::path& target, const std::string& extra, const std::string& needle) {
  const fs::path out = fx.dir / "out.safetensors", met = fx.dir / "out.json";
  fs::remove(out);
  fs::remove(met);
  const std::string model_before = bytes(fx.model);
  const auto r = run_cli("edit " + fx.model.string() + " --source " + fx.source.string() + " --target " + target.string() +
                         " -o " + out.string() + " --metrics " + met.string() + " --octree-depths 4 --iters-per-depth 1 " + extra);
  CAPTURE(r.out);
  CHECK(r.status == 1);
  CHECK(r.out.find(needle) != std::string::npos);
  CHECK(r.out.find(target.filename().string()) != std::string::npos);  // names the file
  CHECK(!fs::exists(out));
  CHECK(!fs::exists(met));
  CHECK(bytes(fx.model) == model_before);
}

}  // namespace

TEST_CASE("mneu edit refuses bad targets with a clear error, writes nothing and leaves the model alone") {
  const Fixture fx;
  SUBCASE("an empty target") {
    const fs::path t = fx.dir / "empty.ply";
    write_ascii_ply(t, {}, {});
    expect_refused(fx, t, "", "no vertices");
  }
  SUBCASE("a target far outside the bounding box") {
    Mesh far = fx.src;
    far.V.col(0).array() += 10.f;
    const fs::path t = fx.dir / "far.ply";
    write_mesh(t.string(), far);
    expect_refused(fx, t, "", "outside the editable box");
  }
  SUBCASE("NaN vertices") {
    const fs::path t = fx.dir / "nan.ply";
    write_ascii_ply(t, {{0, 0, 0}, {0.1f, 0, 0}, {0, NAN, 0}}, {{0, 1, 2}});
    expect_refused(fx, t, "", "NaN");
  }
  SUBCASE("a colour edit of a mesh without colours") {
    Mesh bare = fx.src;
    bare.C.resize(0, 4);
    const fs::path t = fx.dir / "bare.ply";
    write_mesh(t.string(), bare);
    expect_refused(fx, t, "--mode color", "no vertex colours");
    expect_refused(fx, t, "--mode both", "no vertex colours");
  }
}

TEST_CASE("mneu edit --metrics writes Chamfer before/after, colour errors and the preservation PSNR") {
  const Fixture fx;
  // Target: the source with a painted cap and pushed out by 0.04 along x on its +x side.
  Mesh t = fx.src;
  for (Eigen::Index i = 0; i < t.V.rows(); ++i)
    if (t.V(i, 2) > 0.3f) t.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
  const fs::path tp = fx.dir / "painted.ply", out = fx.dir / "edited.safetensors", met = fx.dir / "metrics.json";
  write_mesh(tp.string(), t);
  fs::remove(out);
  fs::remove(met);
  const auto r = run_cli("edit " + fx.model.string() + " --source " + fx.source.string() + " --target " + tp.string() +
                         " -o " + out.string() + " --metrics " + met.string() +
                         " --mode both --octree-depths 4 --iters-per-depth 2 --color-iters 5 --color-batch 64 --views 4 --metrics-views 1"
                         " --metrics-size 16 -q");
  CAPTURE(r.out);
  REQUIRE(r.status == 0);
  CHECK(fs::exists(out));
  std::ifstream f(met);
  const nlohmann::json j = nlohmann::json::parse(f);
  for (const char* k : {"chamfer_before", "chamfer_after", "octree_nodes_per_depth", "node_evaluations_fraction",
                        "painted_error_before", "painted_error_after", "preservation_psnr"}) {
    CAPTURE(k);
    CHECK(j.contains(k));
  }
  CHECK(j["preservation"]["views"] == 1);
  CHECK(j["preservation"]["width"] == 16);
  CHECK(j["painted_error_before"].get<double>() > 0.1);  // the cap was painted far from its extracted grey
  CHECK(r.out.find("preservation: PSNR") != std::string::npos);
  CHECK(j["color_loss"] == "pair");
  CHECK(j["unpainted_targets"] == "render");
  CHECK(j["preserve_weight"].get<double>() > 0);
  CHECK(j["node_schedule"] == (optim::GeometryEditOptions{}.node_schedule_per_node ? "per-node" : "band"));
  // --paper: the paper's choices, and an option given as well wins.
  fs::remove(out);
  fs::remove(met);
  const auto p = run_cli("edit " + fx.model.string() + " --source " + fx.source.string() + " --target " + tp.string() +
                         " -o " + out.string() + " --metrics " + met.string() +
                         " --mode both --octree-depths 4 --iters-per-depth 2 --color-iters 3 --color-batch 32 --views 2 --metrics-views 1"
                         " --metrics-size 8 -q --paper --refresh-every 4 --node-schedule per-node");
  CAPTURE(p.out);
  REQUIRE(p.status == 0);
  std::ifstream g(met);
  const nlohmann::json q = nlohmann::json::parse(g);
  CHECK(q["color_loss"] == "vertex");
  CHECK(q["unpainted_targets"] == "vertex");
  CHECK(q["preserve_weight"].get<double>() == 0);
  CHECK(q["refresh_every"].get<int>() == 4);
  CHECK(q["node_schedule"] == "per-node");
  // --color-tol: a threshold above every colour change finds nothing painted.
  fs::remove(out);
  const auto t2 = run_cli("edit " + fx.model.string() + " --source " + fx.source.string() + " --target " + tp.string() +
                          " -o " + out.string() + " --mode color --color-iters 1 --color-batch 8 --views 2 --color-tol 0.9");
  CHECK(t2.status == 0);
  CHECK(t2.out.find("no painted vertices detected") != std::string::npos);
}

}  // namespace test_cli_edit
