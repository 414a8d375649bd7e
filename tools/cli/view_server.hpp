#pragma once
// tools/cli/view_server.hpp: the local web server of `mneu view` (cpp-httplib).
//
// Routes, a fixed table: no part of a request ever reaches the file system (every file is read at
// start-up; a path matches one of these or gets 404):
//   GET  /  /index.html  /viewer.js  /viewer.css     the page (tools/view/, embedded at build time)
//   GET  /three/three.min.js  /three/OrbitControls.js  Debian's three.js, read at start-up
//   GET  /api/scene                  JSON: frame, models, meshes (counts, edit summaries), gradient, limits
//   GET  /api/mesh/N  /api/grad      a mesh's payload (view_data.hpp)
//   POST /api/render   {"model": i, "camera": CAM}     -> {"job": id}; one worker renders jobs in order
//   GET  /api/render/ID              {"state": queued|running|done|error|cancelled, "done", "total", ...}
//   GET  /api/render/ID/image        the PNG once done
//   POST /api/raster   {"mesh": i | "grad", "camera": CAM}  -> PNG: the mesh through extract/raster.hpp,
//                                    the reference the page's WebGL view is compared with
// CAM = {"c2w": 16 numbers, row-major camera-to-display (OpenCV axes: x right, y down, z forward),
// "fov_x": radians, "width", "height"}: look_at's intrinsics (field/camera.hpp: fx = fy = width / 2 /
// tan(fov_x / 2), cx = width / 2, cy = height / 2, a pixel's ray through its integer index). Rays are
// made in the display frame and mapped to NeuS space (origin S^-1 o, direction normalized A^-1 d).
//
// Limits: request bodies 64 KiB (413 beyond); width and height at most max_render (400); max_queue
// jobs waiting (503); results of the last 16 jobs kept. Requests whose Host header is not a loopback name
// are refused (403: a web page elsewhere cannot reach the server through DNS rebinding) unless the
// server was bound to another host on purpose; POST bodies must be application/json (cross-site forms
// cannot send that without the browser asking first). A failing request answers an error; a failing
// render marks its job "error" with the message; neither stops the server.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <mneu/field/model.hpp>
#include "view_data.hpp"

namespace mneu::cli::view {

struct ServerOptions {
  std::string host = "127.0.0.1";
  bool any_host = false;  // accept any Host header (bound to a non-loopback host on purpose)
  int port = 8765;        // 0: any free port
  int max_render = 1024;
  int max_queue = 4;
  std::string three_dir;
  bool quiet = false;
};

struct ViewModel {
  std::string name;
  NeusModel model;
};

class ViewServer {
 public:
  ViewServer(ViewData data, std::vector<ViewModel> models, const ServerOptions& opt);
  ~ViewServer();
  ViewServer(const ViewServer&) = delete;
  ViewServer& operator=(const ViewServer&) = delete;
  // Binds host:port; returns the port. Error when the address cannot be bound.
  int bind();
  // Serves until stop(); then cancels the render in progress and returns.
  void serve();
  // From any thread (not from a signal handler).
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mneu::cli::view
