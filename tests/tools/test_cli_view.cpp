// mneu view's server: the page and its data, the frames meshes come in, the edit's labels, the gradient
// layer, renders from the page's camera, and what the server refuses (paths outside its table, sizes
// over the caps, foreign hosts), each without stopping it; signals stop it cleanly.
#include <doctest/doctest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include "cli_util.hpp"
#include "fixtures.hpp"
#include "view_util.hpp"
#include <mneu/core/atomic_file.hpp>
#include <mneu/core/image.hpp>
#include <mneu/extract/raster.hpp>
#include <mneu/extract/space.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/model.hpp>
#include <mneu/field/render.hpp>
#include <mneu/mesh/ply.hpp>
#include <mneu/optim/scripted_edits.hpp>

namespace test_cli_view {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;
using nlohmann::json;
using view_test::Process;

namespace {

fs::path fresh(const std::string& name) { return test_fixtures::fresh_dir("cli_view", name); }

// NeuS -> world of the test model: scale 2 and a shift, so that world and NeuS space differ.
Eigen::Matrix4d test_scale_mat() {
  Eigen::Matrix4d S = Eigen::Matrix4d::Identity();
  S.topLeftCorner<3, 3>() *= 2.0;
  S.block<3, 1>(0, 3) << 0.3, -0.2, 0.1;
  return S;
}

// The shipped model with scale_mat replaced in its safetensors header (offsets are relative to the data,
// so a longer header is fine).
std::string model_with_scale_mat(const fs::path& dir, const Eigen::Matrix4d& S) {
  const std::string bytes = mneu::read_file(std::string(MNEU_TEST_DATA) + "/models/scene_small.safetensors");
  std::uint64_t n = 0;
  for (int k = 0; k < 8; ++k) n |= std::uint64_t(std::uint8_t(bytes[k])) << (8 * k);
  json h = json::parse(bytes.substr(8, n));
  json cfg = json::parse(h["__metadata__"]["mneu_config"].get<std::string>());
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) cfg["scale_mat"][r][c] = S(r, c);
  h["__metadata__"]["mneu_config"] = cfg.dump();
  const std::string hs = h.dump();
  std::string out;
  for (int k = 0; k < 8; ++k) out.push_back(char((std::uint64_t(hs.size()) >> (8 * k)) & 0xFF));
  out += hs + bytes.substr(8 + n);
  const std::string path = (dir / "model_s.safetensors").string();
  mneu::write_file_atomic(path, out);
  return path;
}

// A grey sphere of radius r about c (optim/scripted_edits.hpp's icosphere).
mneu::Mesh sphere(double r, const Eigen::Vector3d& c, int levels) {
  mneu::Mesh m = mneu::optim::icosphere(c, r, levels);
  m.C.resize(m.V.rows(), 4);
  m.C.rowwise() = Eigen::RowVector4f(0.5f, 0.5f, 0.5f, 1.f);
  return m;
}

// The scene of these tests, in NeuS space: a source sphere and its edit (a cap pushed out: moved; a
// band repainted: painted; a new small sphere: added), with the labels the edit has by construction.
struct EditScene {
  mneu::Mesh source, edited;
  std::vector<int> labels, source_labels;  // view_data.hpp's codes
};

EditScene edit_scene() {
  EditScene s;
  s.source = sphere(0.5, Eigen::Vector3d::Zero(), 3);
  s.edited = s.source;
  s.labels.assign(std::size_t(s.source.V.rows()), 0);
  s.source_labels.assign(std::size_t(s.source.V.rows()), 0);
  for (Eigen::Index i = 0; i < s.source.V.rows(); ++i) {
    if (s.source.V(i, 2) > 0.2f) {
      s.edited.V.row(i) *= 1.15f;  // 0.075 outward: far above the unchanged tolerance, within the move radius
      s.labels[std::size_t(i)] = s.source_labels[std::size_t(i)] = 1;
    } else if (s.source.V(i, 0) > 0.25f) {
      s.edited.C.row(i) << 0.9f, 0.1f, 0.1f, 1.f;
      s.labels[std::size_t(i)] = 3;
    }
  }
  const mneu::Mesh extra = sphere(0.1, Eigen::Vector3d(0, 0, 0.8), 2);
  const Eigen::Index n0 = s.edited.V.rows();
  mneu::Mesh e = s.edited;
  e.V.conservativeResize(n0 + extra.V.rows(), 3);
  e.C.conservativeResize(n0 + extra.V.rows(), 4);
  e.V.bottomRows(extra.V.rows()) = extra.V;
  e.C.bottomRows(extra.V.rows()) = extra.C;
  e.F.conservativeResize(s.edited.F.rows() + extra.F.rows(), 3);
  e.F.bottomRows(extra.F.rows()) = extra.F.array() + std::int32_t(n0);
  s.edited = e;
  s.labels.resize(std::size_t(e.V.rows()), 2);
  return s;
}

// Files of the scene: the source in world z-up (as mneu extract writes it), the edit in world y-up with
// mneu's comments, and the edit in world z-up without any comment (as Blender exports it).
struct SceneFiles {
  std::string model, source, edited_y, edited_bare;
  Eigen::Matrix4d S;
  EditScene scene;
};

SceneFiles scene_files(const fs::path& d) {
  SceneFiles f;
  f.S = test_scale_mat();
  f.model = model_with_scale_mat(d, f.S);
  f.scene = edit_scene();
  mneu::Mesh a = f.scene.source, b = f.scene.edited, c = f.scene.edited;
  mneu::to_file_frame(a, "world", f.S, mneu::UpAxis::Z);
  mneu::to_file_frame(b, "world", f.S, mneu::UpAxis::Y);
  mneu::transform_mesh(c, f.S);
  f.source = (d / "source.ply").string();
  f.edited_y = (d / "edited_y.ply").string();
  f.edited_bare = (d / "edited_bare.ply").string();
  mneu::write_ply(f.source, a);
  mneu::write_ply(f.edited_y, b);
  mneu::write_ply(f.edited_bare, c);
  return f;
}

std::vector<std::string> args(std::initializer_list<std::string> a) { return a; }

// The world position S x of a NeuS-space vertex.
Eigen::Vector3d world(const Eigen::Matrix4d& S, const mneu::Mesh& m, Eigen::Index i) {
  return (S * m.V.row(i).cast<double>().transpose().homogeneous()).head<3>();
}

// A NeuS-space camera as the page sends it: c2w in the world frame (S is a scale and a shift, so the
// rotation is kept and the centre mapped), look_at's intrinsics.
json page_camera(const mneu::Camera& neus_cam, const Eigen::Matrix4d& S) {
  Eigen::Matrix4d c2w = neus_cam.c2w;
  c2w.block<3, 1>(0, 3) = (S * neus_cam.c2w.col(3)).head<3>();
  json m = json::array();
  for (int k = 0; k < 16; ++k) m.push_back(c2w(k / 4, k % 4));
  return {{"c2w", m}, {"fov_x", 2 * std::atan(0.5 * neus_cam.width / neus_cam.fx)}, {"width", neus_cam.width},
          {"height", neus_cam.height}};
}

// Waits for a render job to leave the queue and its run; its last status.
json wait_job(int port, int job, double timeout = 120) {
  const auto t0 = std::chrono::steady_clock::now();
  json s;
  while (view_test::seconds_since(t0) < timeout) {
    const auto r = view_test::get(port, "/api/render/" + std::to_string(job));
    s = json::parse(r.body, nullptr, false);
    if (s.is_discarded() || (s.value("state", "") != "queued" && s.value("state", "") != "running")) return s;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return s;
}

int start_render(int port, const json& cam, int model = 0) {
  const auto r = view_test::post(port, "/api/render", json{{"model", model}, {"camera", cam}}.dump());
  REQUIRE(r.status == 200);
  return json::parse(r.body)["job"].get<int>();
}

}  // namespace

TEST_CASE("mneu view: the page, three.js, and every mesh in the world frame, z up, with the edit's labels") {
  const fs::path d = fresh("scene");
  const SceneFiles f = scene_files(d);
  Process p(args({"view", f.model, "--mesh", f.source, "--mesh", f.edited_y, "--mesh", f.edited_bare, "--port", "0"}));
  REQUIRE_MESSAGE(p.ready(), p.output());
  const int port = p.port();
  CHECK(p.output().find("http://127.0.0.1:") != std::string::npos);
  const auto page = view_test::get(port, "/");
  CHECK(page.status == 200);
  CHECK(page.body.find("<script src=\"three/three.min.js\">") != std::string::npos);
  CHECK(page.body.find("<script src=\"viewer.js\">") != std::string::npos);
  // three.js is Debian's file, served unchanged; the viewer and its style are the page's own.
  CHECK(view_test::get(port, "/three/three.min.js").body == mneu::read_file("/usr/share/javascript/three/build/three.min.js"));
  CHECK(view_test::get(port, "/three/OrbitControls.js").body ==
        mneu::read_file("/usr/share/javascript/three/examples/js/controls/OrbitControls.js"));
  CHECK(view_test::get(port, "/viewer.js").body.find("window.mneuView") != std::string::npos);
  CHECK(view_test::get(port, "/viewer.css").status == 200);

  const json scene = json::parse(view_test::get(port, "/api/scene").body);
  CHECK(scene["mode"] == "server");
  REQUIRE(scene["models"].size() == 1);
  CHECK(scene["models"][0]["name"] == "model_s.safetensors");
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) CHECK(scene["frame"]["scale_mat"][r][c].get<double>() == f.S(r, c));
  REQUIRE(scene["meshes"].size() == 3);
  CHECK(scene["meshes"][0]["diff"].is_null());
  const mneu::Mesh* neus[3] = {&f.scene.source, &f.scene.edited, &f.scene.edited};
  for (int i = 0; i < 3; ++i) {
    CAPTURE(i);
    const auto pl = view_test::decode_payload(view_test::get(port, "/api/mesh/" + std::to_string(i)).body);
    REQUIRE(pl.ok);
    const mneu::Mesh& m = *neus[i];
    REQUIRE(pl.header["vertices"].get<long>() == m.V.rows());
    REQUIRE(pl.f32.at("position").size() == std::size_t(m.V.rows()) * 3);
    CHECK(scene["meshes"][i]["vertices"].get<long>() == m.V.rows());
    double err = 0;
    for (Eigen::Index v = 0; v < m.V.rows(); ++v)
      for (int k = 0; k < 3; ++k) err = std::max(err, std::abs(double(pl.f32.at("position")[std::size_t(v) * 3 + k]) - world(f.S, m, v)[k]));
    CHECK(err < 1e-5);  // y-up and untagged files land on the same world, z-up vertices
    const auto& idx = pl.u32.at("index");
    REQUIRE(idx.size() == std::size_t(m.F.rows()) * 3);
    CHECK(idx[3 * 7 + 1] == std::uint32_t(m.F(7, 1)));
    // Colours: the file's bytes.
    const mneu::Mesh file = mneu::read_ply(i == 0 ? f.source : i == 1 ? f.edited_y : f.edited_bare);
    REQUIRE(pl.u8.at("color").size() == std::size_t(m.V.rows()) * 3);
    int colour_wrong = 0;
    for (Eigen::Index v = 0; v < m.V.rows(); ++v)
      for (int k = 0; k < 3; ++k) colour_wrong += int(pl.u8.at("color")[std::size_t(v) * 3 + k]) != int(std::lround(file.C(v, k) * 255.0));
    CHECK(colour_wrong == 0);
    if (i == 0) {
      CHECK(pl.u8.count("label") == 0);
      continue;
    }
    const auto& lab = pl.u8.at("label");
    const auto& slab = pl.u8.at("source_label");
    REQUIRE(lab.size() == f.scene.labels.size());
    REQUIRE(slab.size() == f.scene.source_labels.size());
    int wrong = 0, wrong_src = 0;
    for (std::size_t v = 0; v < lab.size(); ++v) wrong += int(lab[v]) != f.scene.labels[v];
    for (std::size_t v = 0; v < slab.size(); ++v) wrong_src += int(slab[v]) != f.scene.source_labels[v];
    CHECK(wrong == 0);
    CHECK(wrong_src == 0);
    const json& diff = scene["meshes"][i]["diff"];
    CHECK(diff["added"].get<long>() == std::count(f.scene.labels.begin(), f.scene.labels.end(), 2));
    CHECK(diff["moved"].get<long>() == std::count(f.scene.labels.begin(), f.scene.labels.end(), 1));
    CHECK(diff["painted"].get<long>() == std::count(f.scene.labels.begin(), f.scene.labels.end(), 3));
    CHECK(diff["removed"].get<long>() == 0);
  }
  CHECK(p.stop(SIGTERM) == 0);
  CHECK(p.output().find("mneu view: stopped") != std::string::npos);
}

TEST_CASE("mneu view: no request path reaches the file system") {
  const fs::path d = fresh("paths");
  const SceneFiles f = scene_files(d);
  const std::string secret = "mneu-view-secret-4f1c";
  mneu::write_file_atomic((d / "secret.txt").string(), secret + "\n");
  Process p(args({"view", f.model, "--mesh", f.source, "--port", "0"}));
  REQUIRE_MESSAGE(p.ready(), p.output());
  const int port = p.port();
  const std::string abs = (d / "secret.txt").string(), passwd = "root:x:0:0";
  const std::vector<std::string> targets = {
      "/../../../../etc/passwd", "/..%2f..%2f..%2f..%2fetc%2fpasswd", "/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
      "/%252e%252e/%252e%252e/etc/passwd", "/three/../../../../../etc/passwd", "/three/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
      "/three/three.module.js", "/three/examples/js/controls/OrbitControls.js", "/viewer.js/../../../../etc/passwd",
      "/api/mesh/../../../../etc/passwd", "/api/mesh/0/../../secret.txt", "/api/mesh/-1", "/api/mesh/3",
      "/api/mesh/1234567", "/..\\..\\..\\etc\\passwd", "//etc/passwd", "/etc/passwd", abs, "/" + abs,
      "/secret.txt", "/source.ply", "/" + f.source, "/%2F" + abs.substr(1), "/.%2e/secret.txt", "/index.html%00.ply",
      "http://127.0.0.1/etc/passwd", "../../etc/passwd", "*"};
  for (const auto& t : targets) {
    CAPTURE(t);
    const auto r = view_test::get(port, t);
    CHECK((r.status == 404 || r.status == 400));
    CHECK(r.body.find(passwd) == std::string::npos);
    CHECK(r.body.find(secret) == std::string::npos);
    CHECK(r.body.find("ply") == std::string::npos);
  }
  CHECK(view_test::get(port, "/").status == 200);  // still serving
  CHECK(p.stop(SIGTERM) == 0);
}

TEST_CASE("mneu view: sizes are capped, bad requests answer errors, foreign hosts are refused, the server goes on") {
  const fs::path d = fresh("caps");
  const SceneFiles f = scene_files(d);
  Process p(args({"view", f.model, "--mesh", f.source, "--port", "0", "--max-render", "16"}));
  REQUIRE_MESSAGE(p.ready(), p.output());
  const int port = p.port();
  const mneu::Camera cam = mneu::look_at({2, 0.5, 1}, {0, 0, 0}, {0, 0, 1}, 16, 12, 0.9);
  const json good = page_camera(cam, f.S);
  auto render_with = [&](const json& c, int model = 0) {
    return view_test::post(port, "/api/render", json{{"model", model}, {"camera", c}}.dump());
  };
  auto error_of = [](const view_test::Reply& r) { return json::parse(r.body, nullptr, false).value("error", std::string()); };
  json big = good;
  big["width"] = 17;
  auto r = render_with(big);
  CHECK(r.status == 400);
  CHECK(error_of(r).find("'width' is 17, expected 1 to 16") != std::string::npos);
  json zero = good;
  zero["height"] = 0;
  CHECK(render_with(zero).status == 400);
  json scaled = good;
  scaled["c2w"][0] = 2.0;  // not a rotation
  r = render_with(scaled);
  CHECK(r.status == 400);
  CHECK(error_of(r).find("rigid") != std::string::npos);
  json fov = good;
  fov["fov_x"] = "wide";
  CHECK(render_with(fov).status == 400);
  CHECK(render_with(good, 1).status == 400);  // one model only
  r = view_test::post(port, "/api/render", "{\"model\": 0, \"camera\": ");
  CHECK(r.status == 400);
  CHECK(error_of(r).find("not a JSON object") != std::string::npos);
  CHECK(view_test::post(port, "/api/render", json{{"model", 0}, {"camera", good}}.dump(), "text/plain").status == 415);
  CHECK(view_test::post(port, "/api/render", std::string(100000, ' ')).status == 413);  // over the 64 KiB body cap
  CHECK(view_test::post(port, "/api/raster", json{{"mesh", 7}, {"camera", good}}.dump()).status == 400);
  CHECK(view_test::get(port, "/api/render/999").status == 404);
  const auto foreign = view_test::get(port, "/api/scene", "mneu.example.com");  // a DNS-rebinding page's Host
  CHECK(foreign.status == 403);
  CHECK(foreign.body.find("meshes") == std::string::npos);
  CHECK(view_test::get(port, "/api/scene", "localhost").status == 200);
  // The queue holds 4: a fifth waiting render is refused, then all finish and a new one runs.
  json largest = good;
  largest["width"] = largest["height"] = 16;
  std::vector<int> jobs;
  int refused = 0;
  for (int k = 0; k < 10; ++k) {
    r = render_with(largest);
    if (r.status == 200) jobs.push_back(json::parse(r.body)["job"].get<int>());
    if (r.status == 503) {
      ++refused;
      CHECK(error_of(r).find("queue is full") != std::string::npos);
    }
  }
  CHECK(refused >= 1);
  // The 4 waiting; a fifth when the worker had taken the first before the queue filled (not so on a
  // loaded machine: 4 measured with the optim suite beside it).
  CHECK(jobs.size() >= 4);
  for (int j : jobs) CHECK(wait_job(port, j)["state"] == "done");
  CHECK(wait_job(port, start_render(port, good))["state"] == "done");
  CHECK(p.stop(SIGTERM) == 0);
}

TEST_CASE("mneu view: a render from the page's camera is the NeuS renderer's image from that camera") {
  const fs::path d = fresh("render");
  const SceneFiles f = scene_files(d);
  Process p(args({"view", f.model, f.model, "--mesh", f.source, "--port", "0", "-q"}));
  REQUIRE_MESSAGE(p.ready(), p.output());
  const int port = p.port();
  // In NeuS space, rendered here directly; the server gets the same camera in the world frame.
  const mneu::Camera cam = mneu::look_at({1.9, -1.2, 1.1}, {0.05, 0, 0.1}, {0, 0, 1}, 40, 30, 0.8);
  const json status = wait_job(port, start_render(port, page_camera(cam, f.S), 1));
  REQUIRE(status["state"] == "done");
  CHECK(status["done"].get<long>() == 40 * 30);
  const auto img = view_test::get(port, "/api/render/" + std::to_string(status["job"].get<int>()) + "/image");
  REQUIRE(img.status == 200);
  const mneu::Image8 got = mneu::decode_png(img.body, "render");
  REQUIRE(got.width == 40);
  REQUIRE(got.height == 30);
  const mneu::NeusModel model = mneu::load_model(f.model);
  const mneu::Tensorf rays = mneu::camera_rays(cam);
  const mneu::Tensorf rgb = mneu::render_rays(model, rays, mneu::RenderOptions{}).rgb;
  int max_diff = 0, differ = 0;
  double sum = 0;
  for (int i = 0; i < 40 * 30; ++i)
    for (int c = 0; c < 3; ++c) {
      const int want = int(std::lround(std::clamp(rgb(i, c), 0.f, 1.f) * 255.f));
      const int dlt = std::abs(int(got.data[std::size_t(i) * 3 + c]) - want);
      max_diff = std::max(max_diff, dlt);
      differ += dlt > 0;
      sum += want;
    }
  CHECK(sum > 40 * 30 * 3 * 10);  // the object is in view: not a black image
  CHECK(max_diff <= 2);           // rays equal up to float rounding through the world frame
  CHECK(differ <= 12);
  // A job not yet done has no image; the rasterizer's reference is the mesh from the same camera.
  const auto ras = view_test::post(port, "/api/raster", json{{"mesh", 0}, {"camera", page_camera(cam, f.S)}}.dump());
  REQUIRE(ras.status == 200);
  const mneu::Image8 raster = mneu::decode_png(ras.body, "raster");
  mneu::Mesh world_mesh = mneu::read_ply(f.source);
  mneu::Camera world_cam = cam;
  world_cam.c2w.block<3, 1>(0, 3) = (f.S * cam.c2w.col(3)).head<3>();
  const mneu::Image8 want = mneu::rasterize_mesh(world_mesh, world_cam);
  REQUIRE(raster.data.size() == want.data.size());
  std::size_t same = 0;
  for (std::size_t i = 0; i < want.data.size(); ++i) same += std::abs(int(raster.data[i]) - int(want.data[i])) <= 1;
  CHECK(double(same) >= 0.99 * double(want.data.size()));
  CHECK(p.stop(SIGINT) == 0);
}

TEST_CASE("mneu view: SIGINT during a render stops the server within moments, exit 0") {
  const fs::path d = fresh("sigint");
  const SceneFiles f = scene_files(d);
  Process p(args({"view", f.model, "--port", "0"}));
  REQUIRE_MESSAGE(p.ready(), p.output());
  const mneu::Camera cam = mneu::look_at({2, 0, 1}, {0, 0, 0}, {0, 0, 1}, 512, 512, 0.9);
  const int job = start_render(p.port(), page_camera(cam, f.S));
  const auto t0 = std::chrono::steady_clock::now();
  json s;
  while (view_test::seconds_since(t0) < 60) {
    s = json::parse(view_test::get(p.port(), "/api/render/" + std::to_string(job)).body);
    if (s["done"].get<long>() > 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  REQUIRE(s["state"] == "running");
  CHECK(p.stop(SIGINT, 120) == 0);
  // It stopped after the block of rays in progress (a few hundred), not after the 262144 of the render.
  CHECK(p.output().find("render 1: model_s.safetensors 512x512 cancelled") != std::string::npos);
  CHECK(p.output().find("mneu view: stopped") != std::string::npos);
}

TEST_CASE("mneu view: listens on 127.0.0.1 only unless --host is given, which warns") {
  const fs::path d = fresh("host");
  const SceneFiles f = scene_files(d);
  // The listening socket's local address in /proc/net/tcp: 0100007F is 127.0.0.1, 00000000 any address.
  auto listen_address = [](int port) {
    std::ifstream in("/proc/net/tcp");
    std::string line;
    char hex[8];
    std::snprintf(hex, sizeof hex, "%04X", port);
    while (std::getline(in, line)) {
      std::istringstream ss(line);
      std::string sl, local, remote, st;
      ss >> sl >> local >> remote >> st;
      if (st == "0A" && local.size() > 5 && local.substr(local.size() - 4) == hex) return local.substr(0, local.size() - 5);
    }
    return std::string();
  };
  {
    Process p(args({"view", "--mesh", f.source, "--port", "0"}));
    REQUIRE_MESSAGE(p.ready(), p.output());
    CHECK(listen_address(p.port()) == "0100007F");
    CHECK(p.output().find("warning") == std::string::npos);
    CHECK(p.stop() == 0);
  }
  Process p(args({"view", "--mesh", f.source, "--port", "0", "--host", "0.0.0.0"}));
  REQUIRE_MESSAGE(p.ready(), p.output());
  CHECK(listen_address(p.port()) == "00000000");
  CHECK(p.output().find("warning: --host 0.0.0.0: the viewer is reachable from other machines") != std::string::npos);
  CHECK(view_test::get(p.port(), "/api/scene", "my-workstation").status == 200);  // any Host, as asked
  CHECK(p.stop() == 0);
}

TEST_CASE("mneu view: bad arguments and inputs exit with one clear message") {
  const fs::path d = fresh("bad");
  const SceneFiles f = scene_files(d);
  auto r = run_cli("view");
  CHECK(r.status == 2);
  CHECK(r.out.find("give at least one MODEL, --mesh FILE or --grad FILE") != std::string::npos);
  r = run_cli("view " + f.source);
  CHECK(r.status == 2);
  CHECK(r.out.find("is a mesh: pass meshes with --mesh") != std::string::npos);
  r = run_cli("view " + (d / "missing.safetensors").string());
  CHECK(r.status == 1);
  CHECK(r.out.find("missing.safetensors") != std::string::npos);
  r = run_cli("view --mesh " + (d / "missing.ply").string());
  CHECK(r.status == 1);
  CHECK(r.out.find("missing.ply: no such file") != std::string::npos);
  mneu::write_file_atomic((d / "broken.ply").string(), "ply\nformat ascii 1.0\nelement vertex 3\n");
  r = run_cli("view --mesh " + (d / "broken.ply").string());
  CHECK(r.status == 1);
  CHECK(r.out.find("broken.ply") != std::string::npos);
  r = run_cli("view --mesh " + f.source + " --grad " + f.source);
  CHECK(r.status == 1);
  CHECK(r.out.find("has no grad_mag vertex property") != std::string::npos);
  r = run_cli("view --mesh " + f.source + " --three " + d.string());
  CHECK(r.status == 1);
  CHECK(r.out.find("libjs-three") != std::string::npos);
  Process first(args({"view", "--mesh", f.source, "--port", "0"}));
  REQUIRE(first.ready());
  r = run_cli("view --mesh " + f.source + " --port " + std::to_string(first.port()));
  CHECK(r.status == 1);
  CHECK(r.out.find("cannot listen there") != std::string::npos);
  CHECK(first.stop() == 0);
}

TEST_CASE("mneu view --grad: grad_mag, dL/dV in the world frame (a covector) and the parameter table") {
  const fs::path d = fresh("grad");
  const SceneFiles f = scene_files(d);
  // In NeuS coordinates on purpose (z up: the target has no comments, so it is in the source's axes): the
  // viewer maps dL/dx_neus to the world as A^-T g = g / 2.
  const std::string g = (d / "grad.ply").string(), gj = (d / "grad.json").string();
  auto r = run_cli("grad " + f.model + " --source " + f.source + " --target " + f.edited_bare + " -o " + g +
                   " --space neus --octree-depth 5 --target-samples 2000 --eikonal-points 64 --json > " + gj);
  REQUIRE_MESSAGE(r.status == 0, mneu::read_file(gj));
  const mneu::Mesh gm = mneu::read_ply(g);
  auto sc = [&](const char* name) {
    for (const auto& [n, v] : gm.scalars)
      if (n == name) return v;
    FAIL("no " << name);
    return std::vector<float>();
  };
  const std::vector<float> mag = sc("grad_mag"), gx = sc("gx"), gy = sc("gy"), gz = sc("gz");
  Process p(args({"view", f.model, "--mesh", f.source, "--grad", g, "--port", "0"}));  // grad.json found beside it
  REQUIRE_MESSAGE(p.ready(), p.output());
  const json scene = json::parse(view_test::get(p.port(), "/api/scene").body);
  REQUIRE(scene["grad"].is_object());
  CHECK(scene["grad"]["mode"] == "geometry");
  CHECK(scene["grad"]["vectors"] == true);
  CHECK(scene["grad"]["report_file"] == "grad.json");
  std::istringstream js(mneu::read_file(gj));
  json report;
  js >> report;
  CHECK(scene["grad"]["report"]["params"] == report["params"]);
  const auto pl = view_test::decode_payload(view_test::get(p.port(), "/api/grad").body);
  REQUIRE(pl.ok);
  REQUIRE(pl.f32.at("grad_mag") == mag);
  const auto& G = pl.f32.at("grad");
  REQUIRE(G.size() == mag.size() * 3);
  double err = 0, top = 0;
  for (std::size_t i = 0; i < mag.size(); ++i) {
    err = std::max({err, std::abs(G[3 * i] - gx[i] / 2.0), std::abs(G[3 * i + 1] - gy[i] / 2.0), std::abs(G[3 * i + 2] - gz[i] / 2.0)});
    top = std::max(top, double(mag[i]));
  }
  CHECK(top > 0);
  CHECK(err <= 1e-6 * top);
  // The mesh itself in the world frame: S x for the NeuS-space file.
  double perr = 0;
  for (Eigen::Index v = 0; v < gm.V.rows(); ++v)
    for (int k = 0; k < 3; ++k) perr = std::max(perr, std::abs(double(pl.f32.at("position")[std::size_t(v) * 3 + k]) - world(f.S, gm, v)[k]));
  CHECK(perr < 1e-5);
  CHECK(p.stop() == 0);
  mneu::write_file_atomic((d / "bad.json").string(), "{\"params\": [{\"name\": 3}]}");
  r = run_cli("view --grad " + g + " --grad-json " + (d / "bad.json").string());
  CHECK(r.status == 1);
  CHECK(r.out.find("bad.json: params[0]") != std::string::npos);
}

TEST_CASE("mneu edit --run-dir writes index.html: the viewer with both meshes, the renders and the metrics inside") {
  const fs::path d = fresh("report");
  const SceneFiles f = scene_files(d);
  const fs::path run = d / "run";
  auto r = run_cli("--run-dir " + run.string() + " edit " + f.model + " --source " + f.source + " --target " + f.edited_y +
                   " -o edited.safetensors --octree-depths 4 --iters-per-depth 2 --metrics m.json --metrics-views 1 --metrics-size 16");
  REQUIRE_MESSAGE(r.status == 0, r.out);
  CHECK(r.out.find("report: " + (run / "index.html").string()) != std::string::npos);
  const std::string html = mneu::read_file((run / "index.html").string());
  // Self-contained: nothing is loaded from elsewhere, three.js and the viewer are inline.
  CHECK(html.find("<script src") == std::string::npos);
  CHECK(html.find("<link") == std::string::npos);
  CHECK(html.find(mneu::read_file("/usr/share/javascript/three/build/three.min.js")) != std::string::npos);
  CHECK(html.find("window.mneuView") != std::string::npos);
  const std::string open = "<script type=\"application/json\" id=\"mneu-data\">";
  const auto a = html.find(open), b = html.find("</script>", a);
  REQUIRE(a != std::string::npos);
  const json data = json::parse(html.substr(a + open.size(), b - a - open.size()));
  CHECK(data["mode"] == "report");
  REQUIRE(data["meshes"].size() == 2);
  REQUIRE(data["payloads"].size() == 2);
  const auto src = view_test::decode_payload(view_test::unbase64(data["payloads"][0]));
  const auto dst = view_test::decode_payload(view_test::unbase64(data["payloads"][1]));
  REQUIRE(src.ok);
  REQUIRE(dst.ok);
  CHECK(src.header["vertices"].get<long>() == f.scene.source.V.rows());
  CHECK(dst.header["vertices"].get<long>() == f.scene.edited.V.rows());
  double err = 0;
  for (Eigen::Index v = 0; v < f.scene.edited.V.rows(); ++v)
    for (int k = 0; k < 3; ++k) err = std::max(err, std::abs(double(dst.f32.at("position")[std::size_t(v) * 3 + k]) - world(f.S, f.scene.edited, v)[k]));
  CHECK(err < 1e-5);
  int wrong = 0;
  for (std::size_t v = 0; v < f.scene.labels.size(); ++v) wrong += int(dst.u8.at("label")[v]) != f.scene.labels[v];
  CHECK(wrong == 0);
  // The renders before and after, embedded byte for byte, with the camera they were made from.
  REQUIRE(data["images"].size() == 2);
  const char* files[2] = {"render_before.png", "render_after.png"};
  for (int k = 0; k < 2; ++k) {
    const json& im = data["images"][k];
    CHECK(im["name"] == files[k]);
    CHECK(im["width"] == 128);
    CHECK(view_test::unbase64(im["data"]) == mneu::read_file((run / files[k]).string()));
    REQUIRE(im["camera"].is_object());
    CHECK(im["camera"]["width"] == 128);
  }
  CHECK(data["metrics"] == json::parse(mneu::read_file((run / "m.json").string())));
  // Without --run-dir there is no report.
  const fs::path plain = d / "plain";
  fs::create_directories(plain);
  r = run_cli("edit " + f.model + " --source " + f.source + " --target " + f.edited_y + " -o " + (plain / "e.safetensors").string() +
              " --octree-depths 4 --iters-per-depth 1 -q");
  REQUIRE(r.status == 0);
  CHECK(!fs::exists(plain / "index.html"));
}

}  // namespace test_cli_view
