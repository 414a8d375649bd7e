// The CLI's octree options (--octree-from source [edited], --max-nodes) and real-scene cameras
// (--dataset with a NeuS/IDR folder and its masks) on `mneu extract` and `mneu edit`.
#include <doctest/doctest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include <mneu/core/image.hpp>
#include <mneu/core/npy.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/dataset.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/mesh/topology.hpp>

namespace test_cli_octree_cameras {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using namespace mneu;

namespace {

const std::string kCkpt = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";

fs::path tmpdir() {
  const fs::path d = fs::temp_directory_path() / "mneu_test_cli_octree_cameras";
  fs::create_directories(d);
  return d;
}

// A NeuS/IDR folder of `views` sphere cameras, size x size, every mask pixel `mask` (no mask/ if < 0).
void neus_folder(const fs::path& dir, int views, int size, int mask) {
  fs::remove_all(dir);
  fs::create_directories(dir / "image");
  const auto cams = sphere_cameras(views, 2.5, size, size, 0.9);
  std::map<std::string, NpyArray> npz;
  for (std::size_t i = 0; i < cams.size(); ++i) {
    Eigen::Matrix4d K4 = Eigen::Matrix4d::Identity();
    K4.topLeftCorner<3, 3>() = cams[i].K();
    const std::string name = "00" + std::to_string(i) + ".png";
    npz["world_mat_" + std::to_string(i)] = npy_array(Tensor<double>(K4 * cams[i].c2w.inverse()));
    npz["scale_mat_" + std::to_string(i)] = npy_array(Tensor<double>(Eigen::Matrix4d::Identity()));
    write_png((dir / "image" / name).string(), Image8{size, size, 3, std::vector<std::uint8_t>(std::size_t(size * size * 3), 120)});
    if (mask < 0) continue;
    fs::create_directories(dir / "mask");
    write_png((dir / "mask" / name).string(), Image8{size, size, 1, std::vector<std::uint8_t>(std::size_t(size * size), std::uint8_t(mask))});
  }
  write_npz((dir / "cameras_sphere.npz").string(), npz);
}

// Vertices whose colour is not the unseen grey (128 as stored).
long coloured(const Mesh& m) {
  long n = 0;
  for (Eigen::Index i = 0; i < m.C.rows(); ++i) n += std::abs(m.C(i, 0) - 128.f / 255.f) > 1e-3f;
  return n;
}

long long number_after(const std::string& text, const std::string& pattern) {
  std::smatch mt;
  REQUIRE(std::regex_search(text, mt, std::regex(pattern)));
  return std::stoll(mt[1].str());
}

}  // namespace

TEST_CASE("mneu extract --colors --dataset reads a NeuS/IDR folder's cameras and keeps only pairs inside its masks") {
  const fs::path d = tmpdir(), ds = d / "neus", out = d / "c.ply";
  auto extract = [&](const std::string& extra) {
    fs::remove(out);
    const auto r = run_cli("extract " + kCkpt + " -o " + out.string() + " --res 32 --colors --dataset " + ds.string() + extra);
    CAPTURE(r.out);
    REQUIRE(r.status == 0);
    return std::pair{r.out, read_mesh(out.string())};
  };
  neus_folder(ds, 3, 24, -1);  // no masks
  const auto [log_plain, plain] = extract("");
  CHECK(log_plain.find("3 cameras,") != std::string::npos);
  CHECK(log_plain.find("with masks") == std::string::npos);
  CHECK(coloured(plain) > 0);
  neus_folder(ds, 3, 24, 255);  // masks holding the whole image: every pair stays
  const auto [log_full, full] = extract("");
  CHECK(log_full.find("3 cameras, 3 with masks") != std::string::npos);
  REQUIRE(full.C.rows() == plain.C.rows());
  CHECK((full.C - plain.C).cwiseAbs().maxCoeff() <= 1.5f / 255);
  neus_folder(ds, 3, 24, 0);  // empty masks: no pair is left, every vertex is the unseen grey
  const auto [log_empty, empty] = extract("");
  CHECK(coloured(empty) == 0);
  // The summary counts the visible pairs over the masked cameras as over the plain ones (the masked
  // path renders camera by camera, so a borderline pair or two may differ), and none in empty masks.
  const long long pairs_plain = number_after(log_plain, R"((\d+) visible pairs)");
  const long long pairs_full = number_after(log_full, R"((\d+) visible pairs)");
  CHECK(pairs_plain > 100);
  CHECK(std::abs(pairs_full - pairs_plain) <= pairs_plain / 100);
  CHECK(number_after(log_empty, R"((\d+) visible pairs)") == 0);
  CHECK(number_after(log_empty, R"((\d+) borderline re-rendered)") == 0);
  // A folder that is neither layout: exit 1, saying what was expected, nothing written.
  fs::remove_all(d / "none");
  fs::create_directories(d / "none");
  fs::remove(out);
  const auto r = run_cli("extract " + kCkpt + " -o " + out.string() + " --res 24 --colors --dataset " + (d / "none").string());
  CHECK(r.status == 1);
  CHECK(r.out.find("cameras_sphere.npz") != std::string::npos);
  CHECK_FALSE(fs::exists(out));
}

TEST_CASE("mneu edit --mode color --dataset trains on a NeuS/IDR folder's cameras") {
  const fs::path d = tmpdir(), ds = d / "neus_edit", model = d / "m.safetensors", src = d / "src.ply",
                 tgt = d / "painted.ply", out = d / "edited.safetensors";
  neus_folder(ds, 3, 32, 255);
  save_model(NeusModel(ModelConfig::small(), 3), model.string());
  fs::remove(src);
  REQUIRE(run_cli("extract " + model.string() + " -o " + src.string() + " --res 14 --colors --views 3 -q").status == 0);
  Mesh t = read_mesh(src.string());
  for (Eigen::Index i = 0; i < t.V.rows(); ++i)
    if (t.V(i, 2) > 0.2f) t.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
  write_mesh(tgt.string(), t);
  fs::remove(out);
  const auto r = run_cli("edit " + model.string() + " --source " + src.string() + " --target " + tgt.string() + " -o " +
                         out.string() + " --mode color --color-iters 3 --color-batch 64 --dataset " + ds.string());
  CAPTURE(r.out);
  REQUIRE(r.status == 0);
  CHECK(number_after(r.out, "pairs from ([0-9]+) cameras") == 3 + 30);  // the folder's 3 and 30 augmentation cameras
  CHECK(fs::exists(out));
}

TEST_CASE("mneu extract --octree-from source edited: the edit at full depth, the rest within --max-nodes") {
  const fs::path d = tmpdir(), model = d / "o.safetensors", src = d / "osrc.ply", edited = d / "oedit.ply",
                 out = d / "oct.ply";
  save_model(NeusModel(ModelConfig::small(), 5), model.string());
  fs::remove(src);
  REQUIRE(run_cli("extract " + model.string() + " -o " + src.string() + " --res 24 -q").status == 0);
  Mesh e = read_mesh(src.string());
  for (Eigen::Index i = 0; i < e.V.rows(); ++i)
    if (e.V(i, 0) > 0.3f) e.V.row(i) *= 1.15f;  // the +x side pushed out
  write_mesh(edited.string(), e);
  auto run = [&](const std::string& extra) {
    fs::remove(out);
    const auto r = run_cli("extract " + model.string() + " -o " + out.string() + " --octree-depth 6 --octree-from " +
                           src.string() + " " + edited.string() + extra);
    CAPTURE(r.out);
    REQUIRE(r.status == 0);
    CHECK(topology_report(read_mesh(out.string()).V, read_mesh(out.string()).F).watertight);
    return r.out;
  };
  const std::string full = run(" --max-nodes 0");
  CHECK(full.find("the rest of the surface at 6") != std::string::npos);
  const long long n_full = number_after(full, "\\), ([0-9]+) nodes");
  const std::string budget = run(" --max-nodes " + std::to_string(n_full - 1));
  CHECK(budget.find("the rest of the surface at 5") != std::string::npos);
  CHECK(number_after(budget, "\\), ([0-9]+) nodes") < n_full);
  // One mesh refines its whole surface; three are bad usage, as is a negative budget.
  CHECK(run(" --max-nodes 0").size() > 0);
  CHECK(run_cli("extract " + model.string() + " -o " + out.string() + " --force --octree-depth 5 --octree-from " +
                src.string() + " " + src.string() + " " + src.string()).status == 2);
  CHECK(run_cli("extract " + model.string() + " -o " + out.string() + " --force --octree-depth 5 --octree-from " +
                src.string() + " --max-nodes -1").status == 2);
}

TEST_CASE("mneu edit --max-nodes bounds each depth's octree; the metrics keep the nodes per depth") {
  const fs::path d = tmpdir(), model = d / "e.safetensors", src = d / "esrc.ply", tgt = d / "etgt.ply";
  save_model(NeusModel(ModelConfig::small(), 7), model.string());
  fs::remove(src);
  REQUIRE(run_cli("extract " + model.string() + " -o " + src.string() + " --res 20 -q").status == 0);
  Mesh t = read_mesh(src.string());
  for (Eigen::Index i = 0; i < t.V.rows(); ++i)
    if (t.V(i, 2) > 0.25f) t.V(i, 2) += 0.05f;
  write_mesh(tgt.string(), t);
  auto nodes = [&](const std::string& budget) {
    const fs::path out = d / "e_out.safetensors", met = d / "e_out.json";
    fs::remove(out);
    fs::remove(met);
    const auto r = run_cli("edit " + model.string() + " --source " + src.string() + " --target " + tgt.string() + " -o " +
                           out.string() + " --metrics " + met.string() + " --octree-depths 4,6 --iters-per-depth 1 --max-nodes " + budget + " -q");
    CAPTURE(r.out);
    REQUIRE(r.status == 0);
    std::ifstream f(met);
    return nlohmann::json::parse(f)["octree_nodes_per_depth"].get<std::vector<long long>>();
  };
  const auto free = nodes("0");
  REQUIRE(free.size() == 2);
  const auto tight = nodes(std::to_string(free[1] - 1));  // depth 6 no longer fits at full depth
  REQUIRE(tight.size() == 2);
  CHECK(tight[1] < free[1]);
  CHECK(tight[0] == free[0]);  // depth 4 fits either way
  CHECK(run_cli("edit " + model.string() + " --source " + src.string() + " --target " + tgt.string() + " -o " +
                (d / "x.safetensors").string() + " --max-nodes -5").status == 2);
}

}  // namespace test_cli_octree_cameras
