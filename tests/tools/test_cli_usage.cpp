// tests/tools/test_cli_usage.cpp: the command line in mneu's voice: typos named with the nearest command
// or option, readable value errors, fixed choices listed in help (exit 2 on a bad one), required options
// marked, help grouped by workflow with examples, `mneu help CMD`, old option names still accepted with
// a note, "colour" and "color" both accepted, --version with the commit.
#include <doctest/doctest.h>

#include <unistd.h>

#include <filesystem>
#include <sstream>

#include <nlohmann/json.hpp>

#include "cli_util.hpp"

namespace test_cli_usage {  // each test file in its own namespace: the suites are unity builds

namespace fs = std::filesystem;

namespace {

bool has(const std::string& s, const std::string& what) { return s.find(what) != std::string::npos; }

// Every line of an error's output starts with "mneu: " or is an indented continuation.
bool mneu_voice(const std::string& out) {
  std::stringstream ss(out);
  std::string line;
  bool any = false;
  while (std::getline(ss, line)) {
    if (line.empty()) continue;
    if (line.rfind("mneu: ", 0) != 0 && line.rfind("  ", 0) != 0) return false;
    any = true;
  }
  return any;
}

const std::string kModel = std::string(MNEU_TEST_DATA) + "/models/scene_small.safetensors";

struct Case {
  std::string args, expect;
};

// Each: exit 2, the expected words, every line in mneu's voice, and none of CLI11's 300-digit ranges.
void check_usage_errors(const std::vector<Case>& cases) {
  for (const Case& c : cases) {
    CAPTURE(c.args);
    const CliResult r = run_cli(c.args);
    INFO(r.out);
    CHECK(r.status == 2);
    CHECK(has(r.out, c.expect));
    CHECK(mneu_voice(r.out));
    CHECK_FALSE(has(r.out, "000000"));
  }
}

}  // namespace

TEST_CASE("a mistyped command or option is named with the nearest one, in mneu's voice, exit 2") {
  check_usage_errors({Case{"trian", "unknown command 'trian'; did you mean 'train'?"},
                        Case{"--threads 2 extrct", "did you mean 'extract'?"},
                        Case{"bench mpl", "unknown command 'bench mpl'; did you mean 'bench mlp'?"},
                        Case{"help rendr", "did you mean 'render'?"},
                        Case{"train builtin -o x.safetensors --iter 5", "`mneu train` has no option --iter; did you mean --iters?"},
                        Case{"render m.safetensors --orbt 3 -o v", "did you mean --orbit?"},
                        Case{"render m.safetensors --orbit 3 --up y -o v", "has no option --up; did you mean --orbit-up?"},
                        Case{"extract m.safetensors -o m.ply --colours --veiws 8", "did you mean --views?"},
                        Case{"info", "`mneu info` needs model"},
                        Case{"import ckpt.pth", "`mneu import` needs -o,--output"},
                      Case{"", "give a command: demo, train, import"}});
}

TEST_CASE("values are checked with readable messages: whole numbers, bounds, finite numbers, fixed choices") {
  const std::string t = "train builtin -o x.safetensors ";
  check_usage_errors({Case{t + "--iters abc", "--iters must be a whole number >= 1, got 'abc'"},
                        Case{t + "--iters 0", "--iters must be a whole number >= 1, got 0"},
                        Case{t + "--iters 2.5", "--iters must be a whole number >= 1, got '2.5'"},
                        Case{t + "--lr -1", "--lr must be a number > 0, got -1"},
                        Case{t + "--lr nan", "--lr must be a finite number > 0, got 'nan'"},
                        Case{t + "--preset large", "--preset must be one of small, neus, got 'large'"},
                        Case{"--threads -3 gradcheck", "--threads must be a whole number >= 0, got -3"},
                        Case{"extract m.safetensors -o m.ply --res 1", "--res must be a whole number in [2, 4096], got 1"},
                        Case{"extract m.safetensors -o m.ply --space wrld", "--space must be one of world, neus, got 'wrld' "
                                                                            "(did you mean world?)"},
                      Case{"render m.safetensors --orbit 2 --orbit-up w -o v", "--orbit-up must be one of z, y, x, -z, -y, -x"},
                      Case{"render m.safetensors --orbit 2 -o v --fast-importance 30",
                           "--fast-importance (30) must be a multiple of the up-sampling steps (--up-steps, 4)"},
                      Case{"edit m.safetensors --source s.ply --target t.ply -o e.safetensors --fast-importance 2",
                           "--fast-importance (2) must be a multiple of the up-sampling steps (--up-steps, 4)"},
                      Case{"extract m.safetensors -o m.ply --colors --fast-importance 6",
                           "--fast-importance (6) must be a multiple of the up-sampling steps (--up-steps, 4)"},
                      Case{"edit m.safetensors --source s.ply --target t.ply -o e.safetensors --mode paint",
                           "--mode must be one of geometry, color, both"},
                      Case{"edit m.safetensors --source s.ply --target t.ply -o e.safetensors --octree-depths 7,13",
                           "--octree-depths must be a whole number in [1, 12], got 13"},
                      Case{"edit m.safetensors --target t.ply -o e.safetensors", "`mneu edit` needs --source"},
                      Case{"grad m.safetensors --target t.ply -o g.ply --mode both", "--mode must be one of geometry, color"},
                      Case{"demo --iters-per-depth 0", "--iters-per-depth must be a whole number >= 1, got 0"},
                      Case{"batch jobs.jsonl --shrad 0/2", "did you mean --shard?"}});
}

TEST_CASE("help: fixed choices and bounds listed, required options marked, defaults shown") {
  const CliResult e = run_cli("extract --help");
  REQUIRE(e.status == 0);
  CHECK(has(e.out, "{world,neus}"));
  CHECK(has(e.out, "{z,y}"));
  CHECK(has(e.out, "in [2, 4096]; default 128"));
  const CliResult i = run_cli("import --help");
  REQUIRE(i.status == 0);
  std::stringstream ss(i.out);
  std::string line, out_line;
  while (std::getline(ss, line))
    if (has(line, "--output")) out_line = line;
  CHECK(has(out_line, "REQUIRED"));
  const CliResult r = run_cli("render --help");
  CHECK(has(r.out, "{z,y,x,-z,-y,-x}"));
  CHECK(has(r.out, "Cameras:"));    // options grouped
  CHECK(has(r.out, "Rendering:"));
  const CliResult ed = run_cli("edit --help");
  for (const char* s : {"Geometry:", "Colour:", "Metrics:", "--mode {geometry,color,both}", "--source TEXT REQUIRED",
                        "--octree-depths N,...", "in [1, 12]; default 7,8,9", "--iters-per-depth N",
                        "--color-loss {pair,vertex}", "--unpainted-targets {render,vertex}", "--paper", "--strict"}) {
    CAPTURE(s);
    CHECK(has(ed.out, s));
  }
  // The editor's options in their groups: the octree's node budget with the geometry, the painted
  // threshold and the colour loss's form with the colour.
  const auto at = [&](const char* s) { return ed.out.find(s); };
  CHECK(at("Geometry:") < at("--max-nodes"));
  CHECK(at("--max-nodes") < at("Colour:"));
  CHECK(at("Colour:") < at("--color-tol"));
  CHECK(at("Colour:") < at("--color-loss {"));
  CHECK(at("--color-tol") < at("Metrics:"));
  CHECK(at("--unpainted-targets {") < at("Metrics:"));
}

TEST_CASE("mneu --help lists the commands by workflow; every command's help ends with examples") {
  const CliResult r = run_cli("--help");
  REQUIRE(r.status == 0);
  const std::vector<std::string> order{"demo", "train", "import", "info", "extract", "edit", "render", "motion",
                                       "grad", "query", "gradcheck", "batch", "bench"};
  std::size_t at = r.out.find("Workflow");
  REQUIRE(at != std::string::npos);
  for (const auto& c : order) {
    const std::size_t p = r.out.find("\n  " + c + " ", at);
    CAPTURE(c);
    REQUIRE(p != std::string::npos);
    at = p;
  }
  CHECK(r.out.find("Inspection") < r.out.find("\n  grad "));
  CHECK(has(r.out, "mneu help CMD"));
  // Every command, and every benchmark, has an examples footer and names the global options.
  const CliResult l = run_cli("help options --json");
  REQUIRE(l.status == 0);
  const nlohmann::json j = nlohmann::json::parse(l.out);
  int n = 0;
  for (const auto& item : j["commands"].items()) {
    const std::string cmd = item.key();  // a plain variable: clang 14's lambdas (CAPTURE) cannot capture a binding
    if (cmd == "(global)") continue;
    CAPTURE(cmd);
    const CliResult h = run_cli("help " + cmd);
    CHECK(h.status == 0);
    CHECK(has(h.out, "Examples:\n  mneu "));
    CHECK(has(h.out, "Global options"));
    ++n;
  }
  CHECK(n >= 13 + 4);  // the commands and the benchmarks
}

TEST_CASE("mneu help CMD is CMD --help; mneu help bench mlp reaches a benchmark") {
  const CliResult a = run_cli("help extract"), b = run_cli("extract --help");
  CHECK(a.status == 0);
  CHECK(a.out == b.out);
  CHECK(has(a.out, "mneu extract"));
  const CliResult m = run_cli("help bench mlp");
  CHECK(m.status == 0);
  CHECK(has(m.out, "--batch"));
  CHECK(has(m.out, "mneu bench mlp"));
  CHECK(run_cli("help").out == run_cli("--help").out);
}

TEST_CASE("old option names still work and print a note; colour and color are both accepted") {
  const Scratch s("usage_old_names");
  const fs::path d = s.dir;
  const std::string common = " --iters 1 --samples 4 --importance 4 --up-steps 2 --scene-views 2 --scene-size 8";
  const CliResult old = run_cli("train builtin -o " + (d / "a.safetensors").string() + common + " --rays 8");
  INFO(old.out);
  CHECK(old.status == 0);
  CHECK(has(old.out, "mneu: note: --rays is the old name of --batch-rays"));
  const CliResult now = run_cli("train builtin -o " + (d / "b.safetensors").string() + common + " --batch-rays 8");
  CHECK(now.status == 0);
  CHECK_FALSE(has(now.out, "old name"));
  CHECK(read_bytes((d / "a.safetensors").string()) == read_bytes((d / "b.safetensors").string()));
  // --colours = --colors, and the help lists one spelling and says both work.
  const std::string m = d.string() + "/m";
  const CliResult c1 = run_cli("-q extract " + kModel + " -o " + m + "1.ply --res 24 --colours --views 2");
  const CliResult c2 = run_cli("-q extract " + kModel + " -o " + m + "2.ply --res 24 --colors --views 2");
  CHECK(c1.status == 0);
  CHECK(c2.status == 0);
  CHECK(read_bytes(m + "1.ply") == read_bytes(m + "2.ply"));
  CHECK(has(run_cli("extract --help").out, "also works spelled \"colour\""));
}

TEST_CASE("mneu --version names the project version and the commit") {
  const CliResult r = run_cli("--version");
  CHECK(r.status == 0);
  CHECK(has(r.out, "mneu 0.1.0 (commit "));
  CHECK_FALSE(has(r.out, "commit )"));
}

}  // namespace test_cli_usage
