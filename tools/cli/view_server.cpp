// tools/cli/view_server.cpp: see view_server.hpp.
#include "view_server.hpp"

#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <map>
#include <mutex>
#include <thread>

#include <Eigen/LU>
#include <nlohmann/json.hpp>

#include <mneu/core/error.hpp>
#include <mneu/core/image.hpp>
#include <mneu/core/parallel.hpp>
#include <mneu/core/sysinfo.hpp>
#include <mneu/extract/raster.hpp>
#include <mneu/field/camera.hpp>
#include <mneu/field/render.hpp>
#include "render_util.hpp"
#include "view_page.hpp"

namespace mneu::cli::view {

namespace {

using nlohmann::json;

constexpr std::size_t kMaxBody = 64 * 1024;
// Rays per progress step and cancellation check: two of the renderer's chunks (256 rays) per thread. The
// image does not depend on it: a block is a whole number of chunks, so every chunk holds the rays it holds
// in one call over the image.
Eigen::Index render_block() {
  const Eigen::Index chunk = RenderOptions{}.chunk_rays;
  return chunk * std::clamp<Eigen::Index>(2 * current_threads(), 2, 32);
}
constexpr std::size_t kKeptJobs = 16;

// A request the server refuses: HTTP status and the message the page shows.
struct RequestError {
  int status;
  std::string message;
};

void send_json(httplib::Response& res, int status, const json& j) {
  res.status = status;
  res.set_content(j.dump(), "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& message) {
  send_json(res, status, {{"error", message}});
}

json parse_body(const httplib::Request& req) {
  json j = json::parse(req.body, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw RequestError{400, "the request body is not a JSON object"};
  return j;
}

int int_field(const json& j, const char* key, int lo, int hi) {
  if (!j.contains(key) || !j[key].is_number_integer())
    throw RequestError{400, std::string("'") + key + "' must be an integer"};
  const long long v = j[key].get<long long>();
  if (v < lo || v > hi)
    throw RequestError{400, std::string("'") + key + "' is " + std::to_string(v) + ", expected " + std::to_string(lo) +
                                " to " + std::to_string(hi)};
  return int(v);
}

// CAM of view_server.hpp -> a camera in the display frame.
Camera parse_camera(const json& j, int max_size) {
  if (!j.is_object()) throw RequestError{400, "'camera' must be an object {c2w, fov_x, width, height}"};
  Camera c;
  c.width = int_field(j, "width", 1, max_size);
  c.height = int_field(j, "height", 1, max_size);
  if (!j.contains("fov_x") || !j["fov_x"].is_number()) throw RequestError{400, "'fov_x' must be a number (radians)"};
  const double fov = j["fov_x"].get<double>();
  if (!(fov > 0.01 && fov < 3.0)) throw RequestError{400, "'fov_x' must lie in (0.01, 3) radians"};
  c.fx = c.fy = 0.5 * c.width / std::tan(0.5 * fov);
  c.cx = 0.5 * c.width;
  c.cy = 0.5 * c.height;
  const json& m = j.value("c2w", json());
  if (!m.is_array() || m.size() != 16) throw RequestError{400, "'c2w' must be 16 numbers (row-major 4 x 4)"};
  for (int k = 0; k < 16; ++k) {
    if (!m[k].is_number()) throw RequestError{400, "'c2w' must be 16 numbers (row-major 4 x 4)"};
    c.c2w(k / 4, k % 4) = m[k].get<double>();
  }
  const Eigen::Matrix3d R = c.c2w.topLeftCorner<3, 3>();
  const bool rigid = c.c2w.allFinite() && c.c2w.row(3).isApprox(Eigen::RowVector4d(0, 0, 0, 1), 1e-9) &&
                     (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-3 && R.determinant() > 0 &&
                     c.c2w.block<3, 1>(0, 3).norm() < 1e6;
  if (!rigid) throw RequestError{400, "'c2w' must be a finite rigid transform (rotation and translation)"};
  return c;
}

// The camera's rays in NeuS space: origin S^-1 o, direction A^-1 d normalized (A = S's linear part).
Tensorf neus_rays(const Camera& cam, const Eigen::Matrix4d& S) {
  const Eigen::Matrix4d Si = S.inverse();
  const Eigen::Matrix3f A = Si.topLeftCorner<3, 3>().cast<float>();
  const Eigen::Vector3f t = Si.block<3, 1>(0, 3).cast<float>();
  Tensorf rays = camera_rays(cam);
  for (Eigen::Index i = 0; i < rays.rows(); ++i) {
    const Eigen::Vector3f o = rays.row(i).head<3>().transpose(), d = rays.row(i).tail<3>().transpose();
    rays.row(i).head<3>() = (A * o + t).transpose();
    rays.row(i).tail<3>() = (A * d).normalized().transpose();
  }
  return rays;
}

struct Job {
  int id = 0, model = 0;
  Camera cam;
  std::atomic<long> done{0};
  long total = 0;
  std::string state = "queued", error, png;  // guarded by the server's mutex
  double seconds = 0;
};

bool loopback_host(const std::string& host) {
  std::string h = host;
  const auto colon = h.rfind(':');
  if (colon != std::string::npos && h.find(']', colon) == std::string::npos) h = h.substr(0, colon);
  return h.empty() || h == "127.0.0.1" || h == "localhost" || h == "[::1]";
}

}  // namespace

struct ViewServer::Impl {
  ViewData data;
  std::vector<ViewModel> models;
  ServerOptions opt;
  httplib::Server svr;
  std::string page, js, css, scene, three, orbit;
  std::vector<std::string> payloads;
  std::string grad_payload;

  std::mutex mu;
  std::condition_variable cv;
  std::deque<std::shared_ptr<Job>> queue;
  std::map<int, std::shared_ptr<Job>> jobs;
  int next_id = 1;
  std::atomic<bool> stopping{false};
  std::thread worker;

  void routes();
  void render_routes();
  int submit(const json& body);
  json status(const Job& j);
  void worker_loop();
  void run_job(Job& job);
  void forget_old_jobs();
};

ViewServer::ViewServer(ViewData data, std::vector<ViewModel> models, const ServerOptions& opt)
    : impl_(std::make_unique<Impl>()) {
  Impl& s = *impl_;
  s.data = std::move(data);
  s.models = std::move(models);
  s.opt = opt;
  const ThreeJs t = read_three(opt.three_dir.empty() ? kDefaultThreeDir : opt.three_dir);
  s.three = t.three;
  s.orbit = t.orbit_controls;
  s.page = served_page();
  s.js = asset("viewer.js");
  s.css = asset("viewer.css");
  for (const auto& m : s.data.meshes) s.payloads.push_back(encode_mesh(m));
  if (s.data.grad) s.grad_payload = encode_mesh(*s.data.grad);
  json scene = describe(s.data);
  scene["mode"] = "server";
  scene["models"] = json::array();
  for (const auto& m : s.models) scene["models"].push_back({{"name", m.name}});
  scene["limits"] = {{"max_render", opt.max_render}, {"max_request_bytes", kMaxBody}, {"max_queue", opt.max_queue}};
  s.scene = scene.dump();
  s.routes();
  s.render_routes();
}

ViewServer::~ViewServer() {
  stop();
  if (impl_->worker.joinable()) impl_->worker.join();
}

void ViewServer::Impl::routes() {
  svr.new_task_queue = [] { return new httplib::ThreadPool(8); };
  svr.set_payload_max_length(kMaxBody);
  svr.set_keep_alive_timeout(2);
  // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, with which a second viewer binds the same port
  // silently and the two share its connections.
  svr.set_socket_options([](socket_t sock) {
    int yes = 1;
    setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
  });
  svr.set_default_headers({{"Cache-Control", "no-store"}, {"X-Content-Type-Options", "nosniff"},
                           {"Referrer-Policy", "no-referrer"}});
  svr.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    if (!opt.any_host && !loopback_host(req.get_header_value("Host"))) {
      send_error(res, 403, "this server answers only requests addressed to 127.0.0.1 or localhost");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (req.method == "POST" && req.get_header_value("Content-Type").rfind("application/json", 0) != 0) {
      send_error(res, 415, "POST bodies must be application/json");
      return httplib::Server::HandlerResponse::Handled;
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
  svr.set_error_handler([](const httplib::Request&, httplib::Response& res) {
    if (res.body.empty()) send_error(res, res.status, res.status == 404 ? "no such page" : "request refused");
  });
  svr.set_exception_handler([](const httplib::Request&, httplib::Response& res, std::exception_ptr ep) {
    try {
      std::rethrow_exception(ep);
    } catch (const RequestError& e) {
      send_error(res, e.status, e.message);
    } catch (const std::exception& e) {
      send_error(res, 500, e.what());
    } catch (...) {
      send_error(res, 500, "unknown error");
    }
  });
  auto text = [](const std::string* body, const char* type) {
    return [body, type](const httplib::Request&, httplib::Response& res) { res.set_content(*body, type); };
  };
  svr.Get("/", text(&page, "text/html; charset=utf-8"));
  svr.Get("/index.html", text(&page, "text/html; charset=utf-8"));
  svr.Get("/viewer.js", text(&js, "text/javascript; charset=utf-8"));
  svr.Get("/viewer.css", text(&css, "text/css; charset=utf-8"));
  svr.Get("/three/three.min.js", text(&three, "text/javascript; charset=utf-8"));
  svr.Get("/three/OrbitControls.js", text(&orbit, "text/javascript; charset=utf-8"));
  svr.Get("/api/scene", text(&scene, "application/json"));
  svr.Get("/api/grad", [this](const httplib::Request&, httplib::Response& res) {
    if (!data.grad) return send_error(res, 404, "no gradient mesh was given (--grad)");
    res.set_content(grad_payload, "application/octet-stream");
  });
  svr.Get(R"(/api/mesh/(\d{1,6}))", [this](const httplib::Request& req, httplib::Response& res) {
    const std::size_t i = std::stoul(req.matches[1].str());
    if (i >= payloads.size()) return send_error(res, 404, "no mesh " + std::to_string(i));
    res.set_content(payloads[i], "application/octet-stream");
  });
}

void ViewServer::Impl::render_routes() {
  svr.Post("/api/render", [this](const httplib::Request& req, httplib::Response& res) {
    send_json(res, 200, {{"job", submit(parse_body(req))}});
  });
  svr.Get(R"(/api/render/(\d{1,9}))", [this](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> lk(mu);
    const auto it = jobs.find(std::stoi(req.matches[1].str()));
    if (it == jobs.end()) return send_error(res, 404, "no such render (finished renders are kept for a while only)");
    send_json(res, 200, status(*it->second));
  });
  svr.Get(R"(/api/render/(\d{1,9})/image)", [this](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> lk(mu);
    const auto it = jobs.find(std::stoi(req.matches[1].str()));
    if (it == jobs.end()) return send_error(res, 404, "no such render");
    if (it->second->state != "done") return send_error(res, 409, "the render is " + it->second->state);
    res.set_content(it->second->png, "image/png");
  });
  svr.Post("/api/raster", [this](const httplib::Request& req, httplib::Response& res) {
    const json body = parse_body(req);
    const Camera cam = parse_camera(body.value("camera", json()), opt.max_render);
    const DisplayMesh* m = nullptr;
    if (body.value("mesh", json()) == "grad") {
      if (!data.grad) throw RequestError{400, "no gradient mesh was given (--grad)"};
      m = &*data.grad;
    } else {
      if (data.meshes.empty()) throw RequestError{400, "no mesh was given (--mesh)"};
      m = &data.meshes[std::size_t(int_field(body, "mesh", 0, int(data.meshes.size()) - 1))];
    }
    res.set_content(encode_png(rasterize_mesh(m->mesh, cam), "raster"), "image/png");
  });
}

int ViewServer::Impl::submit(const json& body) {
  if (models.empty()) throw RequestError{400, "no model was given: start mneu view with MODEL arguments to render"};
  auto job = std::make_shared<Job>();
  job->model = int_field(body, "model", 0, int(models.size()) - 1);
  job->cam = parse_camera(body.value("camera", json()), opt.max_render);
  job->total = long(job->cam.width) * job->cam.height;
  std::lock_guard<std::mutex> lk(mu);
  if (stopping) throw RequestError{503, "the server is stopping"};
  if (int(queue.size()) >= opt.max_queue)
    throw RequestError{503, "the render queue is full (" + std::to_string(queue.size()) + " waiting): try again when one is done"};
  job->id = next_id++;
  jobs[job->id] = job;
  queue.push_back(job);
  forget_old_jobs();
  cv.notify_one();
  return job->id;
}

void ViewServer::Impl::forget_old_jobs() {
  std::size_t finished = 0;
  for (const auto& [id, j] : jobs) finished += j->state != "queued" && j->state != "running";
  for (auto it = jobs.begin(); it != jobs.end() && finished > kKeptJobs;) {
    if (it->second->state != "queued" && it->second->state != "running") {
      it = jobs.erase(it);
      --finished;
    } else {
      ++it;
    }
  }
}

json ViewServer::Impl::status(const Job& j) {
  json s{{"job", j.id}, {"state", j.state}, {"done", j.done.load()}, {"total", j.total},
         {"width", j.cam.width}, {"height", j.cam.height}, {"model", j.model}};
  if (j.state == "error") s["error"] = j.error;
  if (j.state == "done") s["seconds"] = j.seconds;
  return s;
}

void ViewServer::Impl::worker_loop() {
  for (;;) {
    std::shared_ptr<Job> job;
    {
      std::unique_lock<std::mutex> lk(mu);
      cv.wait(lk, [&] { return stopping || !queue.empty(); });
      if (stopping) break;
      job = queue.front();
      queue.pop_front();
      job->state = "running";
    }
    run_job(*job);
  }
  std::lock_guard<std::mutex> lk(mu);
  for (auto& j : queue) j->state = "cancelled";
  queue.clear();
}

void ViewServer::Impl::run_job(Job& job) {
  const double t0 = now_seconds();
  std::string state = "done", error, png;
  try {
    const Tensorf rays = neus_rays(job.cam, data.S);
    Tensorf rgb(rays.rows(), 3);
    const Eigen::Index block = render_block();
    for (Eigen::Index b = 0; b < rays.rows() && state == "done"; b += block) {
      if (stopping) {
        state = "cancelled";
        break;
      }
      const Eigen::Index n = std::min(block, rays.rows() - b);
      const Tensorf block = rays.middleRows(b, n);
      rgb.middleRows(b, n) = render_rays(models[std::size_t(job.model)].model, block, RenderOptions{}).rgb;
      job.done += long(n);
    }
    if (state == "done") png = encode_png(to_png(rgb, job.cam.width, job.cam.height), "render");
  } catch (const std::exception& e) {  // Error, bad_alloc: the job fails, the server goes on
    state = "error";
    error = e.what();
  } catch (...) {
    state = "error";
    error = "unknown error";
  }
  const double dt = now_seconds() - t0;
  if (!opt.quiet) {
    std::printf("render %d: %s %dx%d %s in %.1f s%s%s\n", job.id, models[std::size_t(job.model)].name.c_str(), job.cam.width,
                job.cam.height, state.c_str(), dt, error.empty() ? "" : ": ", error.c_str());
    std::fflush(stdout);
  }
  std::lock_guard<std::mutex> lk(mu);
  job.state = state;
  job.error = error;
  job.png = std::move(png);
  job.seconds = dt;
}

int ViewServer::bind() {
  Impl& s = *impl_;
  const int port = s.opt.port == 0 ? s.svr.bind_to_any_port(s.opt.host) : (s.svr.bind_to_port(s.opt.host, s.opt.port) ? s.opt.port : -1);
  if (port <= 0)
    throw Error(s.opt.host + ":" + std::to_string(s.opt.port), "",
                "cannot listen there (is the port in use, or the address not this machine's?); try --port 0 for any free port");
  return port;
}

void ViewServer::serve() {
  Impl& s = *impl_;
  s.worker = std::thread([&s] { s.worker_loop(); });
  s.svr.listen_after_bind();
  stop();
  s.worker.join();
}

void ViewServer::stop() {
  Impl& s = *impl_;
  {
    std::lock_guard<std::mutex> lk(s.mu);
    s.stopping = true;
  }
  s.cv.notify_all();
  s.svr.stop();
}

}  // namespace mneu::cli::view
