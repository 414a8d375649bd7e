#include <doctest/doctest.h>

#include <algorithm>

#include <cmath>
#include <filesystem>
#include <limits>
#include <map>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/mesh/edit_match.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/optim/colour_editor.hpp>
#include <mneu/optim/geometry_editor.hpp>

namespace test_cli_grad {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

fs::path fresh(const std::string& name) { return test_fixtures::fresh_dir("cli_grad", name); }

// A UV sphere of radius r (NeuS space, untagged), optionally coloured.
mneu::Mesh uv_sphere(float r, int nu, int nv, bool colour) {
  mneu::Mesh m;
  const int nvert = 2 + nu * (nv - 1);
  m.V.resize(nvert, 3);
  m.V.row(0) << 0, 0, r;
  m.V.row(1) << 0, 0, -r;
  for (int j = 1; j < nv; ++j)
    for (int i = 0; i < nu; ++i) {
      const double th = M_PI * j / nv, ph = 2 * M_PI * i / nu;
      m.V.row(2 + (j - 1) * nu + i) << float(r * std::sin(th) * std::cos(ph)), float(r * std::sin(th) * std::sin(ph)),
          float(r * std::cos(th));
    }
  std::vector<std::array<int, 3>> f;
  auto id = [&](int j, int i) { return 2 + (j - 1) * nu + (i % nu); };
  for (int i = 0; i < nu; ++i) f.push_back({0, id(1, i), id(1, i + 1)});
  for (int j = 1; j < nv - 1; ++j)
    for (int i = 0; i < nu; ++i) {
      f.push_back({id(j, i), id(j + 1, i), id(j + 1, i + 1)});
      f.push_back({id(j, i), id(j + 1, i + 1), id(j, i + 1)});
    }
  for (int i = 0; i < nu; ++i) f.push_back({1, id(nv - 1, i + 1), id(nv - 1, i)});
  m.F.resize(Eigen::Index(f.size()), 3);
  for (std::size_t k = 0; k < f.size(); ++k) m.F.row(Eigen::Index(k)) << f[k][0], f[k][1], f[k][2];
  if (colour) {
    m.C.resize(nvert, 4);
    for (int k = 0; k < nvert; ++k) m.C.row(k) << (m.V(k, 0) > 0 ? 1.f : 0.2f), 0.3f, 0.3f, 1.f;
  }
  return m;
}

// Mean Chamfer in double, by brute force (independent of mneu's k-d trees and tape).
double chamfer_mean(const std::vector<Eigen::Vector3d>& P, const std::vector<Eigen::Vector3d>& Q) {
  double a = 0, b = 0;
  for (const auto& p : P) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& q : Q) best = std::min(best, (p - q).squaredNorm());
    a += best;
  }
  for (const auto& q : Q) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto& p : P) best = std::min(best, (p - q).squaredNorm());
    b += best;
  }
  return a / double(P.size()) + b / double(Q.size());
}

const std::vector<float>& scalar(const mneu::Mesh& m, const std::string& name) {
  for (const auto& [n, v] : m.scalars)
    if (n == name) return v;
  FAIL("no scalar " << name);
  static std::vector<float> none;
  return none;
}

}  // namespace

TEST_CASE("mneu grad: the per-vertex gradient written equals dChamfer/dV by finite differences") {
  const fs::path d = fresh("geometry");
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  const mneu::Mesh target = uv_sphere(0.45f, 24, 12, false);
  mneu::write_ply((d / "t.ply").string(), target);
  const std::string out = (d / "g.ply").string(), tr = (d / "trace.txt").string();
  // --samples 0: the target samples are the target's vertices, so the test knows them.
  auto r = run_cli("grad " + model + " --target " + (d / "t.ply").string() + " -o " + out + " --space neus --target-samples 0" +
                   " --octree-depth 5 --eikonal-points 64 --trace " + tr + " --json");
  REQUIRE(r.status == 0);
  const mneu::Mesh g = mneu::read_ply(out);
  REQUIRE(g.V.rows() > 50);
  REQUIRE(g.has_colors());
  const auto &gx = scalar(g, "gx"), &gy = scalar(g, "gy"), &gz = scalar(g, "gz"), &mag = scalar(g, "grad_mag");
  std::vector<Eigen::Vector3d> P, Q;
  for (Eigen::Index i = 0; i < g.V.rows(); ++i) P.push_back(g.V.row(i).transpose().cast<double>());
  for (Eigen::Index i = 0; i < target.V.rows(); ++i) Q.push_back(target.V.row(i).transpose().cast<double>());
  // Central differences on 25 vertices spread over the mesh, every coordinate.
  const double h = 1e-6;
  double max_err = 0, max_g = 0;
  for (int k = 0; k < 25; ++k) {
    const std::size_t i = std::size_t(k) * P.size() / 25;
    const float gi[3] = {gx[i], gy[i], gz[i]};
    CHECK(mag[i] == doctest::Approx(std::sqrt(gi[0] * gi[0] + gi[1] * gi[1] + gi[2] * gi[2])).epsilon(1e-5));
    for (int c = 0; c < 3; ++c) {
      std::vector<Eigen::Vector3d> Pp = P, Pm = P;
      Pp[i][c] += h;
      Pm[i][c] -= h;
      const double fd = (chamfer_mean(Pp, Q) - chamfer_mean(Pm, Q)) / (2 * h);
      max_err = std::max(max_err, std::abs(fd - double(gi[c])));
      max_g = std::max(max_g, std::abs(fd));
    }
  }
  CHECK(max_g > 0);
  CHECK(max_err <= 1e-3 * max_g + 1e-7);
  // The report: SDF parameters only, with non-zero gradients; the trace names the Chamfer op.
  const json rep = json::parse(r.out.substr(r.out.find('{'), r.out.rfind('}') - r.out.find('{') + 1));
  REQUIRE(rep["params"].size() > 0);
  double total = 0;
  for (const auto& p : rep["params"]) {
    CHECK(p["name"].get<std::string>().rfind("sdf.", 0) == 0);
    total += p["grad_norm"].get<double>();
  }
  CHECK(total > 0);
  const std::string t = mneu::read_file(tr);
  CHECK(t.find("chamfer") != std::string::npos);
  CHECK(t.find(" vertices") != std::string::npos);  // the vertex leaf, by name
  // --up y: the same mesh and gradient in y-up axes, (x, y, z) -> (x, z, -y) for positions and vectors.
  // The target is read in those axes too: give it as a y-up file of the same vertices.
  mneu::Mesh ty = target;
  for (Eigen::Index i = 0; i < ty.V.rows(); ++i) ty.V.row(i) << target.V(i, 0), target.V(i, 2), -target.V(i, 1);
  mneu::write_ply((d / "ty.ply").string(), ty);
  const std::string outy = (d / "gy.ply").string();
  REQUIRE(run_cli("grad " + model + " --target " + (d / "ty.ply").string() + " -o " + outy +
                  " --space neus --target-samples 0 --octree-depth 5 --eikonal-points 64 --up y -q").status == 0);
  const mneu::Mesh y = mneu::read_ply(outy);
  REQUIRE(y.V.rows() == g.V.rows());
  const auto &yx = scalar(y, "gx"), &yy = scalar(y, "gy"), &yz = scalar(y, "gz");
  double dv = 0, dg = 0;
  for (Eigen::Index i = 0; i < g.V.rows(); ++i) {
    const std::size_t k = std::size_t(i);
    dv = std::max({dv, double(std::abs(y.V(i, 0) - g.V(i, 0))), double(std::abs(y.V(i, 1) - g.V(i, 2))),
                   double(std::abs(y.V(i, 2) + g.V(i, 1)))});
    dg = std::max({dg, double(std::abs(yx[k] - gx[k])), double(std::abs(yy[k] - gz[k])), double(std::abs(yz[k] + gy[k]))});
  }
  CHECK(dv < 1e-6);
  CHECK(dg <= 1e-6 * max_g + 1e-9);
  CHECK(std::find(y.comments.begin(), y.comments.end(), "mneu up y") != y.comments.end());
}

TEST_CASE("mneu grad --mode color: dL/dcolour on seen vertices only, colour-network norms") {
  const fs::path d = fresh("color");
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  // The model's own surface (so the depth test passes), painted: red where x > 0.
  REQUIRE(run_cli("extract " + model + " -o " + (d / "s.ply").string() + " --res 24 --space neus -q").status == 0);
  mneu::Mesh t = mneu::read_ply((d / "s.ply").string());
  t.C.resize(t.V.rows(), 4);
  for (Eigen::Index k = 0; k < t.V.rows(); ++k) t.C.row(k) << (t.V(k, 0) > 0 ? 1.f : 0.5f), 0.3f, 0.3f, 1.f;
  mneu::write_ply((d / "t.ply").string(), t);
  const std::string out = (d / "g.ply").string();
  auto r = run_cli("grad " + model + " --target " + (d / "t.ply").string() + " -o " + out +
                   " --mode color --views 4 --pairs 48 --space neus --json");
  REQUIRE(r.status == 0);
  const mneu::Mesh g = mneu::read_ply(out);
  const auto &views = scalar(g, "views"), &mag = scalar(g, "grad_mag");
  int seen = 0;
  for (std::size_t i = 0; i < views.size(); ++i) {
    if (views[i] == 0) CHECK(mag[i] == 0);
    seen += views[i] > 0;
  }
  CHECK(seen > 0);
  const json rep = json::parse(r.out.substr(r.out.find('{'), r.out.rfind('}') - r.out.find('{') + 1));
  double total = 0;
  for (const auto& p : rep["params"]) {
    CHECK(p["name"].get<std::string>().rfind("color.", 0) == 0);
    total += p["grad_norm"].get<double>();
  }
  CHECK(total > 0);
  // A mesh without colours is an error, and nothing is written.
  mneu::write_ply((d / "nc.ply").string(), uv_sphere(0.45f, 16, 8, false));
  r = run_cli("grad " + model + " --target " + (d / "nc.ply").string() + " -o " + (d / "x.ply").string() + " --mode color");
  CHECK(r.status == 1);
  CHECK(r.out.find("no vertex colours") != std::string::npos);
  CHECK(!fs::exists(d / "x.ply"));
}

TEST_CASE("mneu grad shows the edit's own first step: its gradients are those of the editors' first step") {
  // The same inputs to `mneu grad` and to the library's editors (what `mneu edit` runs): a source sphere
  // and a target with its top pushed out and painted. Every parameter's gradient norm must agree.
  const fs::path d = fresh("edit_step");
  const std::string model = std::string(MNEU_TEST_DATA) + "/neus/ckpt_001000.pth";
  mneu::Mesh s = uv_sphere(0.45f, 24, 12, true), t = s;
  for (Eigen::Index i = 0; i < t.V.rows(); ++i)
    if (t.V(i, 2) > 0.3f) {
      t.V(i, 2) += 0.05f;
      t.C.row(i) << 0.1f, 0.9f, 0.1f, 1.f;
    }
  mneu::write_ply((d / "s.ply").string(), s);
  mneu::write_ply((d / "t.ply").string(), t);
  s = mneu::read_ply((d / "s.ply").string());  // as the CLI reads them (colours through uchar)
  t = mneu::read_ply((d / "t.ply").string());
  auto norms_of = [](const json& rep) {
    std::vector<double> n;
    for (const auto& p : rep["params"]) n.push_back(p["grad_norm"].get<double>());
    return n;
  };
  auto check_same = [](const std::vector<double>& cli, const std::vector<mneu::Tensorf>& lib) {
    REQUIRE(cli.size() == lib.size());
    double total = 0;
    for (std::size_t k = 0; k < cli.size(); ++k) {
      CHECK(cli[k] == doctest::Approx(double(lib[k].norm())).epsilon(1e-6));
      total += cli[k];
    }
    CHECK(total > 0);
  };
  const std::string io = " --source " + (d / "s.ply").string() + " --target " + (d / "t.ply").string() + " --space neus --json";
  {
    auto r = run_cli("grad " + model + io + " -o " + (d / "g.ply").string() + " --octree-depth 5 --target-samples 2000 --eikonal-points 64");
    REQUIRE(r.status == 0);
    mneu::NeusModel m = mneu::load_model(model);
    mneu::optim::GeometryEditOptions eo;
    eo.depths = {5};
    eo.target_samples = 2000;
    eo.eikonal_points = 64;
    mneu::optim::GeometryEditor editor(m, s, t, eo);
    editor.set_depth(5);
    check_same(norms_of(json::parse(r.out.substr(r.out.find('{'), r.out.rfind('}') - r.out.find('{') + 1))),
               editor.step(false).grads);
  }
  {
    auto r = run_cli("grad " + model + io + " -o " + (d / "c.ply").string() +
                     " --mode color --views 4 --pairs 200 --color-batch 128 --aug-cameras 4");
    REQUIRE(r.status == 0);
    mneu::NeusModel m = mneu::load_model(model);
    mneu::optim::ColourEditOptions co;
    co.max_pairs = 200;
    co.batch = 128;
    co.aug_cameras = 4;
    mneu::optim::ColourEditor editor(m, t, mneu::classify_edit(s, t).painted, mneu::sphere_cameras(4, 2.5, 256, 256, 0.9), co);
    check_same(norms_of(json::parse(r.out.substr(r.out.find('{'), r.out.rfind('}') - r.out.find('{') + 1))),
               editor.step(false).grads);
  }
}

TEST_CASE("mneu grad's step options are mneu edit's: the same names, defaults and help") {
  // grad binds the library's option structs through the helpers edit uses: every option of its
  // Geometry and Colour groups but the single depth is one of edit's, with edit's default and help, and
  // the depth's default is the first of edit's schedule.
  const CliResult r = run_cli("help options --json");
  REQUIRE(r.status == 0);
  const json j = json::parse(r.out);
  std::map<std::string, json> edit;
  for (const auto& o : j["commands"]["edit"]) edit[o["name"].get<std::string>()] = o;
  int shared = 0;
  for (const auto& o : j["commands"]["grad"]) {
    const std::string name = o["name"], group = o["group"];
    if (group != "Geometry" && group != "Colour") continue;
    CAPTURE(name);
    if (name == "--octree-depth") {
      REQUIRE(edit.count("--octree-depths"));
      const json depths = json::parse(edit["--octree-depths"]["default"].get<std::string>());
      REQUIRE(depths.size() > 0);
      CHECK(o["default"].get<std::string>() == std::to_string(depths[0].get<int>()));
      continue;
    }
    REQUIRE(edit.count(name));
    CHECK(o["default"] == edit[name]["default"]);
    CHECK(o["help"] == edit[name]["help"]);
    ++shared;
  }
  CHECK(shared >= 15);  // the loss, the octree, the pairs and cameras, the painted test
}

}  // namespace test_cli_grad
