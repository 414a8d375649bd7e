// mneu view: the field, its meshes, an edit and its gradient in a browser.
//
//   mneu view [MODEL ...] [--mesh a.ply ...] [--grad grad.ply [--grad-json grad.json]] [--port P] [--host H]
//
// A local web server (tools/cli/view_server.hpp) serving one page (tools/view/) on three.js from
// Debian's libjs-three: orbit, pan and zoom over the meshes (in the scene's world, z up), layers for each
// mesh, the edit's difference of each later mesh against the first (vertices coloured by the labels of
// mesh/edit_match.hpp), the gradient of `mneu grad` (grad_mag as a colour ramp, arrows along -dL/dV for
// the largest, the parameter-norm table of `mneu grad --json`), and "render this view": the page sends
// its camera, the server renders each MODEL from it with the NeuS renderer and the page shows the
// renders beside the mesh view (before / after for two models). Bound to 127.0.0.1 unless --host says
// otherwise; Ctrl-C (SIGINT) or SIGTERM stops it cleanly (exit 0).
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <future>
#include <thread>

#include <mneu/core/error.hpp>
#include "common.hpp"
#include "io_util.hpp"
#include "options.hpp"
#include "view_page.hpp"
#include "view_server.hpp"

namespace mneu::cli {
namespace view_cmd {  // named: the CLI is a unity build

struct Opts {
  std::vector<std::string> models, meshes;
  std::string grad, grad_json, host = "127.0.0.1", three = view::kDefaultThreeDir;
  int port = 8765, max_render = 1024;
};

// SIGINT and SIGTERM write a byte to this pipe (all a signal handler may safely do); a thread reading
// it stops the server.
int stop_pipe[2] = {-1, -1};
void on_stop_signal(int) {
  const char c = 1;
  [[maybe_unused]] const ssize_t n = write(stop_pipe[1], &c, 1);
}

// Installs the handlers for the lifetime of the object and restores the previous ones after.
class StopSignals {
 public:
  StopSignals() {
    if (pipe(stop_pipe) != 0) throw Error("mneu view", "", "cannot create a pipe for the stop signals");
    fcntl(stop_pipe[1], F_SETFL, O_NONBLOCK);
    struct sigaction sa {};
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, &old_int_);
    sigaction(SIGTERM, &sa, &old_term_);
    struct sigaction ign {};
    ign.sa_handler = SIG_IGN;
    sigemptyset(&ign.sa_mask);
    sigaction(SIGPIPE, &ign, &old_pipe_);  // a browser closing a connection early is not an error
  }
  ~StopSignals() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
    sigaction(SIGPIPE, &old_pipe_, nullptr);
    close(stop_pipe[0]);
    close(stop_pipe[1]);
    stop_pipe[0] = stop_pipe[1] = -1;
  }
  // Waits for a signal, or for `done` to become ready; true for a signal.
  static bool wait(const std::shared_future<void>& done) {
    for (;;) {
      if (done.wait_for(std::chrono::seconds(0)) == std::future_status::ready) return false;
      pollfd p{stop_pipe[0], POLLIN, 0};
      if (poll(&p, 1, 100) > 0) return true;
    }
  }

 private:
  struct sigaction old_int_ {}, old_term_ {}, old_pipe_ {};
};

bool is_loopback(const std::string& host) { return host == "127.0.0.1" || host == "localhost" || host == "::1"; }

int run(const Opts& o, bool host_given, const Globals& g) {
  if (o.models.empty() && o.meshes.empty() && o.grad.empty())
    throw UsageError("give at least one MODEL, --mesh FILE or --grad FILE to view");
  if (o.models.size() > 4) throw UsageError("at most 4 models (their renders are shown side by side)");
  for (const auto& m : o.models) {
    const std::string ext = std::filesystem::path(m).extension().string();
    if (ext == ".ply" || ext == ".obj" || ext == ".PLY" || ext == ".OBJ")
      throw UsageError(m + " is a mesh: pass meshes with --mesh (MODEL arguments are .safetensors or .pth files)");
  }
  if (o.port < 0 || o.port > 65535) throw UsageError("--port must be 0 (any free port) to 65535");
  std::vector<view::ViewModel> models;
  for (const auto& m : o.models) models.push_back({std::filesystem::path(m).filename().string(), load_model_arg(m, std::nullopt)});
  view::ViewInputs in;
  in.meshes = o.meshes;
  in.grad = o.grad;
  in.grad_json = o.grad_json;
  if (!models.empty()) in.model_scale_mat = models.front().model.config().scale_mat;
  if (!o.grad_json.empty() && o.grad.empty()) throw UsageError("--grad-json needs --grad (the PLY it describes)");
  view::ViewData data = view::load_view_data(in);
  view::ServerOptions so;
  so.host = o.host;
  so.any_host = host_given && !is_loopback(o.host);
  so.port = o.port;
  so.max_render = o.max_render;
  so.three_dir = o.three;
  so.quiet = g.quiet;
  if (so.any_host)
    std::fprintf(stderr, "mneu: warning: --host %s: the viewer is reachable from other machines; whoever reaches "
                         "port %d sees the loaded meshes and can run renders on this machine\n", o.host.c_str(), o.port);
  const std::size_t n_meshes = data.meshes.size();
  view::ViewServer server(std::move(data), std::move(models), so);
  const int port = server.bind();
  StopSignals signals;
  const std::string shown = o.host.find(':') != std::string::npos ? "[" + o.host + "]" : o.host;
  std::printf("mneu view: http://%s:%d/  (%zu model%s, %zu mesh%s%s; Ctrl-C stops)\n", shown.c_str(), port,
              o.models.size(), o.models.size() == 1 ? "" : "s", n_meshes, n_meshes == 1 ? "" : "es",
              o.grad.empty() ? "" : ", a gradient");
  std::fflush(stdout);
  std::promise<void> served;
  std::shared_future<void> done = served.get_future().share();
  std::thread watcher([&] {
    if (!StopSignals::wait(done)) return;
    // stop() before the server has started listening does nothing: repeat until serve() returns
    do server.stop();
    while (done.wait_for(std::chrono::milliseconds(100)) != std::future_status::ready);
  });
  server.serve();
  served.set_value();
  watcher.join();
  std::printf("mneu view: stopped\n");
  return 0;
}

Register reg("view", "look at meshes, an edit, its gradient and the field's renders in a browser (a local web server)",
             [](CLI::App& sub, Globals& g) -> Runner {
               auto o = std::make_shared<Opts>();
               opt(sub, "models", o->models, "models to render from the page's camera (.safetensors or .pth; two: "
                   "before and after)");
               opt(sub, "--mesh", o->meshes, "a mesh to show (.ply or .obj; repeat it); later meshes are edits of the "
                   "first, shown with the edit's labels")->expected(1)->multi_option_policy(CLI::MultiOptionPolicy::TakeAll);
               const std::string gr = "Gradient";
               opt(sub, "--grad", o->grad, "the PLY `mneu grad` wrote: grad_mag as a colour ramp, arrows for the largest").group(gr);
               opt(sub, "--grad-json", o->grad_json, "what `mneu grad --json` printed (the parameter-norm table); default: "
                   "the --grad file's name with .json, when it exists").group(gr);
               const std::string sv = "Server";
               CLI::Option* host = opt(sub, "--host", o->host, "address to listen on (anything but loopback exposes the "
                                       "viewer to the network)").group(sv).get();
               opt(sub, "--port", o->port, "port (0: any free port)").range(0, 65535).group(sv);
               opt(sub, "--max-render", o->max_render, "largest width and height of a render request").range(16, 4096).group(sv);
               opt(sub, "--three", o->three, "three.js directory (Debian's libjs-three)").group(sv);
               examples(sub, {"mneu view model.safetensors edited.safetensors --mesh source.ply --mesh edited.ply",
                              "mneu view --mesh source.ply --mesh edited.ply --grad grad.ply",
                              "mneu view model.safetensors --mesh source.ply --port 0"});
               return [o, host, &g] { return run(*o, host->count() > 0, g); };
             });

}  // namespace view_cmd
}  // namespace mneu::cli
